"""Core data types shared by datasets, methods and the scorer.

A :class:`Scan` is one LiDAR revolution with its pose and (optional) ground truth.
Labels follow the LiDAR-MOS convention: ``-1`` ignore, ``0`` static, ``1`` moving.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mos4d_bench.labels import LIDAR_MOS_MOVING, LIDAR_MOS_STATIC

IGNORE = -1
STATIC = 0
MOVING = 1

# Official SemanticKITTI MOS prediction export values.
EXPORT_STATIC, EXPORT_MOVING = LIDAR_MOS_STATIC, LIDAR_MOS_MOVING


@dataclass
class Scan:
    """One LiDAR scan.

    Attributes:
        index: the scan's frame number in its dataset (the ``NNNNNN`` of its files).
        timestamp: seconds since the sequence start.
        points: float32 (M, 3) x, y, z in the sensor frame.
        remission: float32 (M,) or None.
        pose: float64 (4, 4) sensor-to-world transform in the LiDAR frame.
        labels: int8 (M,) with -1 ignore / 0 static / 1 moving, or None when unlabeled.
        semantic: uint16 (M,) raw semantic ids, or None.
        instance: uint16 (M,) raw instance ids, or None.
        extras: per-point extras aligned with ``points`` (e.g. ``speed``, ``agent_class``
            from the simulator) and per-scan facts.
        source_index: int64 (M,) index of each kept point in the source file when some
            points were dropped (non-finite coordinates); None when the file was kept whole.
        n_source: number of points in the source file (== M unless points were dropped).
    """

    index: int
    timestamp: float
    points: np.ndarray
    pose: np.ndarray
    remission: np.ndarray | None = None
    labels: np.ndarray | None = None
    semantic: np.ndarray | None = None
    instance: np.ndarray | None = None
    extras: dict[str, Any] = field(default_factory=dict)
    source_index: np.ndarray | None = None
    n_source: int | None = None

    def __post_init__(self) -> None:
        if self.n_source is None:
            self.n_source = len(self.points)

    def __len__(self) -> int:
        return len(self.points)

    @property
    def is_labeled(self) -> bool:
        return self.labels is not None

    def points4(self) -> np.ndarray:
        """(M, 4) float32 x, y, z, remission (0 where the sensor gives none), a fresh array.

        One block copy when ``points`` and ``remission`` are views of one (M, 4) buffer (as
        read from a ``.bin``); otherwise the columns are assembled.
        """
        wide = xyzr_view(self.points)
        rem = self.remission
        if (wide is not None and rem is not None and rem.dtype == np.float32 and rem.strides == (16,)
                and rem.__array_interface__["data"][0] == self.points.__array_interface__["data"][0] + 12):
            return wide.copy()
        out = np.empty((len(self.points), 4), dtype=np.float32)
        out[:, :3] = self.points
        out[:, 3] = 0.0 if self.remission is None else self.remission
        return out


def xyzr_view(points: np.ndarray) -> np.ndarray | None:
    """The (M, 4) float32 buffer behind an (M, 3) view of it (a ``.bin`` read), or None.

    Rows of an (M, 3) view taken through its (M, 4) buffer are one contiguous copy each,
    several times faster than gathering a strided array. The buffer's bounds are checked,
    so a view that merely has the right strides is never widened past its memory.
    """
    base = points.base
    if points.dtype != np.float32 or points.ndim != 2 or points.strides != (16, 4) or not isinstance(base, np.ndarray):
        return None
    start, lo = points.__array_interface__["data"][0], base.__array_interface__["data"][0]
    if not (lo <= start and start + 16 * len(points) <= lo + base.nbytes):
        return None
    return np.lib.stride_tricks.as_strided(points, shape=(len(points), 4), strides=(16, 4), writeable=False)


@dataclass
class StepOutput:
    """What a method returns for one step (the env's action).

    Attributes:
        scores: (M,) moving probabilities in [0, 1] (or 0/1 labels) for the current scan.
        revisions: optional new scores for earlier scans still inside the method's
            horizon, keyed by their ``scan_index``; each array has that scan's length.
    """

    scores: np.ndarray
    revisions: dict[int, np.ndarray] = field(default_factory=dict)


# Agent classes of the synthetic world, stored per point as ``extras["agent_class"]`` (uint8);
# 0 is the static scene. The scorer reports IoU per class with these names.
AGENT_CLASSES = ("scene", "car", "truck", "bus", "cyclist", "pedestrian")

# Speed bins (m/s) for the scorer's breakdown, from ``extras["speed"]``.
SPEED_BINS = (0.0, 0.1, 1.5, 5.0, 10.0, float("inf"))

# Range bins (m) for the scorer's breakdown.
RANGE_BINS = (0.0, 10.0, 20.0, 35.0, 50.0, float("inf"))
