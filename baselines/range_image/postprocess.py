"""Back-projection from the range image to points with RangeNet++'s kNN post-processing.

A range image keeps one point per pixel, so a point hidden behind another in its pixel
would inherit the front point's label, and labels bleed across depth edges. RangeNet++
(Milioto et al. IROS 2019, also used by LMNet) instead lets every point vote among the
``k`` pixels of a ``search`` x ``search`` window around its own pixel whose range is closest
to the point's own range; the range difference is weighted up with the pixel distance by
an inverted Gaussian (``sigma``), and neighbours whose weighted range difference exceeds
``cutoff`` metres do not vote.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F


def inverse_gaussian(search: int, sigma: float) -> torch.Tensor:
    """(search*search,) weights 1 - g / max(g): 0 at the window centre, near 1 at its rim."""
    offsets = torch.arange(search, dtype=torch.float32) - (search - 1) / 2
    dist2 = offsets[:, None] ** 2 + offsets[None, :] ** 2
    g = torch.exp(-dist2 / (2 * sigma**2))
    return (1.0 - g / g.max()).flatten()


def knn_scores(
    range_image: np.ndarray,
    prob_image: np.ndarray,
    py: np.ndarray,
    px: np.ndarray,
    depth: np.ndarray,
    k: int = 5,
    search: int = 5,
    sigma: float = 1.0,
    cutoff: float = 1.0,
) -> np.ndarray:
    """Moving probability of every point from its k nearest pixels in range.

    Args:
        range_image: (H, W) range, negative where empty.
        prob_image: (H, W) moving probability per pixel.
        py, px: (M,) pixel of each point.
        depth: (M,) each point's own range.
        k, search, sigma, cutoff: as in RangeNet++ (5, 5, 1.0, 1.0 m).

    Returns:
        (M,) float32: the mean probability of the voting neighbours (the soft form of
        RangeNet++'s majority vote); a point without any voter keeps its own pixel's value.

    Example:
        >>> import numpy as np
        >>> # A moving object at 5 m fills the centre pixel of a static wall at 20 m; a wall
        >>> # point hidden behind it in the same pixel mostly takes its neighbours' label.
        >>> r = np.full((3, 3), 20.0, np.float32); r[1, 1] = 5.0
        >>> p = np.zeros((3, 3), np.float32); p[1, 1] = 1.0
        >>> s = knn_scores(r, p, np.array([1, 1]), np.array([1, 1]), np.array([5.0, 20.0]), k=5, search=3)
        >>> np.round(s.astype(float), 3).tolist()
        [1.0, 0.2]
    """
    if search % 2 == 0:
        raise ValueError(f"the kNN search window must be odd, got {search}")
    H, W = range_image.shape
    pad = search // 2
    rng = torch.from_numpy(np.ascontiguousarray(range_image, dtype=np.float32))
    rng = torch.where(rng < 0, torch.full_like(rng, float("inf")), rng)  # empty pixels never win
    prob = torch.from_numpy(np.ascontiguousarray(prob_image, dtype=np.float32))
    # Pad by hand: unfold's zero padding would look like a perfect match at range 0.
    # Columns wrap around in azimuth; rows beyond the top and bottom beams are empty.
    rng_p = F.pad(F.pad(rng[None, None], (pad, pad, 0, 0), mode="circular"), (0, 0, pad, pad), value=float("inf"))
    prob_p = F.pad(F.pad(prob[None, None], (pad, pad, 0, 0), mode="circular"), (0, 0, pad, pad))
    flat = torch.from_numpy(py * W + px)
    # One (search^2,) window per point, points as rows so that top-k runs over contiguous memory.
    win_rng = F.unfold(rng_p, search)[0].T[flat]  # (M, S^2)
    win_prob = F.unfold(prob_p, search)[0].T[flat]
    centre = search * search // 2
    own = torch.from_numpy(np.asarray(depth, dtype=np.float32))
    # The point's own pixel stands for the point itself, whichever point the image kept there.
    win_rng[:, centre] = own
    weighted = (win_rng - own[:, None]).abs() * inverse_gaussian(search, sigma)[None]
    k = min(k, search * search)
    distance, nearest = weighted.topk(k, dim=1, largest=False)
    votes_prob = win_prob.gather(1, nearest)
    voter = distance <= cutoff  # on the weighted distance, as RangeNet++ does
    n_votes = voter.sum(1)
    score = (votes_prob * voter).sum(1) / n_votes.clamp(min=1)
    own_pixel = prob[torch.from_numpy(py), torch.from_numpy(px)]
    return torch.where(n_votes > 0, score, own_pixel).numpy().astype(np.float32)


def rangenet_knn_votes(range_image: np.ndarray, label_image: np.ndarray, py: np.ndarray, px: np.ndarray,
                       depth: np.ndarray, nclasses: int, k: int = 5, search: int = 5, sigma: float = 1.0,
                       cutoff: float = 1.0) -> np.ndarray:
    """RangeNet++'s kNN as the LiDAR-MOS release runs it (``postproc/KNN.py``): (M, nclasses) votes.

    Differences from :func:`knn_scores`, all the release's: each neighbour votes with its
    pixel's argmax label (``label_image``); the inverted Gaussian is ``1 - g / sum(g)``;
    ``unfold``'s zero padding stands outside the image (a neighbour at range 0, no azimuth
    wrap); empty pixels are infinitely far; neighbours beyond ``cutoff`` do not vote. The
    release then labels a point with the class of most votes among classes 1.. (never 0,
    unlabeled), the lowest such class on ties and when nobody votes.

    Example:
        >>> r = np.full((3, 3), 20.0, np.float32); r[1, 1] = 5.0
        >>> labels = np.ones((3, 3), np.int64); labels[1, 1] = 2
        >>> votes = rangenet_knn_votes(r, labels, np.array([1, 1]), np.array([1, 1]), np.array([5.0, 20.0]), 3,
        ...                            k=9, search=3)
        >>> votes.tolist()  # the 5 m point: only its own pixel is near; the hidden 20 m point: the wall too
        [[0, 0, 1], [0, 8, 1]]
    """
    if search % 2 == 0:
        raise ValueError(f"the kNN search window must be odd, got {search}")
    H, W = range_image.shape
    pad = (search - 1) // 2
    rng = torch.from_numpy(np.ascontiguousarray(range_image, dtype=np.float32))[None, None]
    flat = torch.from_numpy(np.asarray(py) * W + np.asarray(px))
    win_rng = F.unfold(rng, search, padding=pad)[0][:, flat]  # (S^2, M), zero padding as the release
    win_rng[win_rng < 0] = float("inf")
    own = torch.from_numpy(np.asarray(depth, dtype=np.float32))
    win_rng[(search * search - 1) // 2] = own
    offsets = torch.arange(search, dtype=torch.float32) - (search - 1) / 2.0
    g = torch.exp(-(offsets[None, :] ** 2 + offsets[:, None] ** 2) / (2.0 * sigma**2))
    inv_gauss = (1.0 - g / g.sum()).reshape(-1, 1)  # the 1 / (2 pi sigma^2) factor cancels in g / sum(g)
    distance = (win_rng - own).abs() * inv_gauss
    knn_dist, knn_idx = distance.topk(min(k, search * search), dim=0, largest=False, sorted=False)
    labels = torch.from_numpy(np.ascontiguousarray(label_image, dtype=np.float32))[None, None]
    win_lab = F.unfold(labels, search, padding=pad)[0][:, flat].long()
    votes_lab = win_lab.gather(0, knn_idx)
    if cutoff > 0:
        votes_lab[knn_dist > cutoff] = nclasses  # an extra class for neighbours beyond the cutoff
    votes = torch.zeros(nclasses + 1, len(own), dtype=torch.int64)
    votes.scatter_add_(0, votes_lab, torch.ones_like(votes_lab))
    return votes[:nclasses].T.numpy()


def release_moving_scores(votes: np.ndarray, moving: list[int]) -> np.ndarray:
    """The moving share of the votes for classes 1.. (0 when nobody votes).

    The release labels a point with the most-voted class among 1..n-1, the lowest on ties; with
    the MOS release's classes (0 unlabeled, 1 static, 2 moving) that is moving iff moving votes
    outnumber static ones, i.e. iff this score is > 0.5: the harness' threshold gives the
    release's labels.
    """
    counted = votes[:, 1:].sum(1).astype(np.float32)
    return (votes[:, moving].sum(1) / np.maximum(counted, 1.0)).astype(np.float32)
