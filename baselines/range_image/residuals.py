"""LMNet residual images and the network's input tensor.

A residual image compares the current range image with a past scan moved into the current
sensor frame and re-projected: ``|r_cur - r_past| / r_cur`` where both pixels hold a range
inside ``(min_range, max_range)``, 0 elsewhere (LiDAR-MOS ``utils/gen_residual_images.py``
with ``normalize: True``, 2 and 50 m in its ``config/data_preparing.yaml``). Residual ``j``
compares with the scan ``j + 1`` before; scans before the sequence's start give 0. Moving
objects leave large residuals; static structure cancels out once the ego motion is removed.

Like the release's dataloader, every input channel is 0 outside the projection's mask: the
base channels are normalised with the training set's mean and std, the residuals are not.
The ``lmnet`` convention (see ``projection.py``) builds the range images as the release does,
and moves past scans in float64 homogeneous coordinates before casting to float32.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from mos4d_bench.baselines.range_image.projection import ProjectedScan, RangeProjection

# Channel order of the network input before the residuals.
BASE_CHANNELS = ("range", "x", "y", "z", "remission")


def residual_image(current: np.ndarray, past: np.ndarray, min_range: float = 2.0,
                   max_range: float = 50.0) -> np.ndarray:
    """Normalised range residual of two (H, W) range images (-1 marks empty pixels)."""
    both = (current > min_range) & (current < max_range) & (past > min_range) & (past < max_range)
    out = np.zeros_like(current, dtype=np.float32)
    out[both] = np.abs(current[both] - past[both]) / current[both]
    return out


def to_frame(points: np.ndarray, transform: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) rigid transform to (M, 3) points."""
    # einsum, not @: BLAS threads make skinny (M, 3) x (3, 3) products slow and contended.
    rot, trans = transform[:3, :3].astype(np.float32), transform[:3, 3].astype(np.float32)
    return np.einsum("ij,nj->ni", rot, points[:, :3]) + trans


@dataclass
class Normalisation:
    """Per-channel mean and std of range, x, y, z, remission (computed by the training command)."""

    mean: np.ndarray
    std: np.ndarray

    def to_dict(self) -> dict[str, list[float]]:
        return {"mean": [float(v) for v in self.mean], "std": [float(v) for v in self.std]}

    @classmethod
    def from_dict(cls, data: dict[str, list[float]]) -> Normalisation:
        return cls(np.asarray(data["mean"], np.float32), np.asarray(data["std"], np.float32))


def base_channels(proj: ProjectedScan) -> np.ndarray:
    """(5, H, W) range, x, y, z, remission, zero outside the mask (before normalisation)."""
    image = np.concatenate([proj.range[None], np.moveaxis(proj.xyz, -1, 0), proj.remission[None]]).astype(np.float32)
    image[:, ~proj.mask] = 0.0
    return image


def to_frame_lmnet(points: np.ndarray, transform: np.ndarray) -> np.ndarray:
    """LiDAR-MOS' transform: float64 homogeneous points times the 4x4 matrix, then float32."""
    hom = np.ones((len(points), 4))
    hom[:, :3] = points[:, :3]
    return transform.dot(hom.T).T[:, :3].astype(np.float32)


def normalise(base: np.ndarray, valid: np.ndarray, norm: Normalisation) -> np.ndarray:
    """Standardise the base channels over valid pixels; empty pixels stay 0 (the mean)."""
    out = (base - norm.mean[:, None, None]) / norm.std[:, None, None]
    out[:, ~valid] = 0.0
    return out.astype(np.float32)


class ResidualHistory:
    """Keeps the last ``n_residuals`` scans (sensor-frame points and poses) of a sequence.

    Example:
        >>> import numpy as np
        >>> hist = ResidualHistory(RangeProjection(4, 8, 10.0, -10.0), n_residuals=2)
        >>> pts = np.array([[10.0, 0.0, 0.0]], np.float32)
        >>> proj, res = hist.push(pts, np.eye(4))
        >>> res.shape
        (2, 4, 8)
    """

    def __init__(self, projection: RangeProjection, n_residuals: int = 8, min_range: float = 2.0,
                 max_range: float = 50.0) -> None:
        self.projection = projection
        self.n_residuals = n_residuals
        self.min_range = min_range
        self.max_range = max_range
        self.past: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=n_residuals)

    def reset(self) -> None:
        self.past.clear()

    def push(self, points: np.ndarray, pose: np.ndarray) -> tuple[ProjectedScan, np.ndarray]:
        """Project the current scan, compute its residual images, then remember the scan.

        Returns:
            The projected scan and (n_residuals, H, W) residuals, newest past scan first;
            residuals of past scans that do not exist yet (the sequence start) are 0.
        """
        proj = self.projection.project(points)
        residuals = np.zeros((self.n_residuals, self.projection.H, self.projection.W), np.float32)
        world_to_current = np.linalg.inv(pose)
        lmnet = self.projection.convention == "lmnet"
        limits = (self.min_range, self.max_range)
        current = self.projection.range_image(points, *limits) if lmnet and self.past else proj.range
        for j, (past_points, past_pose) in enumerate(reversed(self.past)):
            move = to_frame_lmnet if lmnet else to_frame
            past_range = self.projection.range_image(move(past_points, world_to_current @ past_pose), *limits)
            residuals[j] = residual_image(current, past_range, self.min_range, self.max_range)
        residuals[:, ~proj.mask] = 0.0
        if self.n_residuals:
            self.past.append((np.ascontiguousarray(points[:, :3], dtype=np.float32), np.asarray(pose, np.float64)))
        return proj, residuals
