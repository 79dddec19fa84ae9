"""Training windows for 4DMOS: read each scan once, stack windows, augment, and prepare the next
window in a background thread while the training step runs.

- :class:`ScanCache` keeps every scan a window has used, cropped to the range and with its
  MOS labels, so that overlapping windows (a window of N scans shares N-1 of them with its
  neighbours, and validation uses the same windows every epoch) never read or crop a scan
  twice. About 1.3 MB per HDL-64 scan at 50 m.
- :func:`window_sample` stacks a window with the method's own :class:`ScanBuffer`, so
  training and inference see the same 4D cloud.
- :func:`augment` is 4DMOS' augmentation of the whole 4D cloud.
- :func:`prefetch` (:mod:`mos4d_bench.training.prefetch`, where the shared epoch loop takes it
  from) runs a preparation function over a list of items one ahead of the consumer, in one
  worker thread, in order: training results do not change.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from mos4d_bench.methods.mos4d.window import ScanBuffer, WindowScan, range_mask
from mos4d_bench.training.prefetch import prefetch

__all__ = ["ScanCache", "augment", "prefetch", "window_sample"]


class ScanCache:
    """Range-cropped scans and their labels, read once per (sequence, scan index, range).

    Entries hold only the kept points (``WindowScan.points`` is ``kept`` there), which is all
    a window needs.
    """

    def __init__(self) -> None:
        self._scans: dict[tuple[int, int, float], tuple[WindowScan, np.ndarray]] = {}

    def __len__(self) -> int:
        return len(self._scans)

    def get(self, seq: Any, i: int, max_range: float) -> tuple[WindowScan, np.ndarray]:
        key = (id(seq), int(i), float(max_range))
        hit = self._scans.get(key)
        if hit is None:
            scan = seq[i]
            points = np.asarray(scan.points, dtype=np.float32)
            keep = range_mask(points, 0.0, max_range)
            kept = np.ascontiguousarray(points[keep])
            hit = (WindowScan(i, kept, scan.pose, keep, kept), scan.labels[keep])
            self._scans[key] = hit
        return hit


def window_sample(seq: Any, end: int, n_scans: int, skip: int, max_range: float, poses: bool = True,
                  cache: ScanCache | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(P, 4) xyzt in the frame of scan ``end`` and (P,) labels for a window ending there.

    Stacked by the method's own :class:`ScanBuffer`, so training and inference see the same
    4D cloud; ``cache`` serves scans already read.
    """
    cache = cache if cache is not None else ScanCache()
    buffer = ScanBuffer(n_scans, 1, use_poses=poses, max_range=max_range)
    labels = []
    for i in [end - k * skip for k in range(n_scans)][::-1]:
        member, member_labels = cache.get(seq, i, max_range)
        buffer.scans.append(member)
        labels.append(member_labels)
    return buffer.window().points, np.concatenate(labels)


def augment(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One rotation about z, flip, scale and shift for the whole 4D cloud, plus jitter per point.

    The rotation is written column by column (numpy's (P, 3) x (3, 3) matmul does not reach
    BLAS and is about 30 times slower); the random draws are those of the plain version.
    """
    out = points.copy()
    angle = rng.uniform(0, 2 * math.pi)
    c, s = math.cos(angle), math.sin(angle)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], np.float32)
    if rng.random() < 0.5:
        rot[:, 1] *= -1  # flip y
    rot *= np.float32(rng.uniform(0.95, 1.05))
    shift = rng.normal(0, [1.0, 1.0, 0.1]).astype(np.float32)
    jitter = rng.normal(0, 0.01, (len(points), 3)).astype(np.float32)
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    for j in range(3):
        col = out[:, j]
        np.multiply(x, rot[j, 0], out=col)
        col += y * rot[j, 1]
        col += z * rot[j, 2]
        col += shift[j]
        col += jitter[:, j]
    return out
