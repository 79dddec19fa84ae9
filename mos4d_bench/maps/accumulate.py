"""A sequence's points in the world frame, accumulated into maps: the cleaned map and the ground-truth map.

The cleaned map holds every point a method left static (its final labels); the ground-truth map every
labelled point with its label (0 static, 1 dynamic), as DynamicMap_Benchmark's ``gt_cloud.pcd``.
Points the dataset ignores (label -1: unlabelled, outliers) are in the cleaned map when kept but not in
the ground truth, so they are never scored. With ``voxel``, each scan is downsampled and then the whole
map, as DynamicMap's ``extract_gtcloud`` does (:func:`~mos4d_bench.maps.metrics.voxel_downsample`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mos4d_bench.datasets import Sequence
from mos4d_bench.maps.metrics import voxel_downsample
from mos4d_bench.types import Scan


def world_points(scan: Scan) -> np.ndarray:
    """The scan's points in the world frame, float64 (M, 3)."""
    pose = np.asarray(scan.pose, dtype=np.float64)
    return np.asarray(scan.points, dtype=np.float64) @ pose[:3, :3].T + pose[:3, 3]


def in_range(scan: Scan, max_range: float = float("inf")) -> np.ndarray:
    """Points closer to the sensor than ``max_range`` (DynamicMap keeps SemanticKITTI's within 50 m)."""
    points = np.asarray(scan.points, dtype=np.float64)
    return np.isfinite(points).all(1) & (np.linalg.norm(points, axis=1) < max_range)


@dataclass
class Cloud:
    """Points (float32 (N, 3)) with one float32 value each (remission or label)."""

    xyz: np.ndarray
    values: np.ndarray

    def __len__(self) -> int:
        return len(self.xyz)


def _downsample(cloud: Cloud, voxel: float | None, labels: bool) -> Cloud:
    if not voxel or not len(cloud):
        return cloud
    if labels:
        xyz, _, nearest = voxel_downsample(cloud.xyz, voxel, labels=cloud.values)
        return Cloud(xyz, nearest.astype(np.float32))
    xyz, means, _ = voxel_downsample(cloud.xyz, voxel, values={"v": cloud.values})
    return Cloud(xyz, means["v"])


@dataclass
class _Parts:
    xyz: list[np.ndarray] = field(default_factory=list)
    values: list[np.ndarray] = field(default_factory=list)

    def add(self, xyz: np.ndarray, values: np.ndarray) -> None:
        self.xyz.append(np.asarray(xyz, np.float32).reshape(-1, 3))
        self.values.append(np.asarray(values, np.float32).reshape(-1))

    def cloud(self) -> Cloud:
        if not self.xyz:
            return Cloud(np.zeros((0, 3), np.float32), np.zeros(0, np.float32))
        return Cloud(np.concatenate(self.xyz), np.concatenate(self.values))


@dataclass
class Maps:
    """The cleaned map (values: remission) and the ground-truth map (values: 0 static, 1 dynamic; None
    without labels), and how many points went where."""

    cleaned: Cloud
    ground_truth: Cloud | None
    n_accumulated: int
    n_dropped: int
    n_ignored: int
    n_unlabeled_scans: int


def accumulate(seq: Sequence, moving: Callable[[Scan], np.ndarray] | None = None, voxel: float | None = None,
               max_range: float = float("inf"), on_scan: Callable[[int, int], None] | None = None) -> Maps:
    """Accumulate ``seq`` into maps, dropping from the cleaned one the points ``moving(scan)`` flags.

    Args:
        seq: an open sequence with poses.
        moving: per scan, a bool mask of the points to drop (a method's final labels); None drops none.
        voxel: downsample each scan, then each map, with a voxel grid of this side (m); None keeps all.
        max_range: only points closer to the sensor count (m).
        on_scan: called with (scans done, scans total), e.g. for a progress bar.
    """
    if not seq.has_poses:
        raise ValueError(f"sequence {seq.name} has no poses: its scans cannot be put into one map")
    cleaned, truth = _Parts(), _Parts()
    n_accumulated = n_dropped = n_ignored = n_unlabeled = 0
    for i, scan in enumerate(seq):
        world = world_points(scan)
        inside = in_range(scan, max_range)
        drop = np.zeros(len(scan), bool) if moving is None else np.asarray(moving(scan), bool)
        if len(drop) != len(scan):
            raise ValueError(f"scan {scan.index}: {len(drop)} labels for {len(scan)} points")
        remission = scan.remission if scan.remission is not None else np.zeros(len(scan), np.float32)
        keep = inside & ~drop
        part = _downsample(Cloud(world[keep].astype(np.float32), remission[keep]), voxel, labels=False)
        cleaned.add(part.xyz, part.values)
        n_accumulated += int(np.count_nonzero(inside))
        n_dropped += int(np.count_nonzero(inside & drop))
        if scan.labels is None:
            n_unlabeled += 1
        else:
            labelled = inside & (scan.labels >= 0)
            n_ignored += int(np.count_nonzero(inside & ~labelled))
            part = _downsample(Cloud(world[labelled].astype(np.float32), scan.labels[labelled] == 1), voxel,
                               labels=True)
            truth.add(part.xyz, part.values)
        if on_scan is not None:
            on_scan(i + 1, len(seq))
    ground_truth = _downsample(truth.cloud(), voxel, labels=True) if truth.xyz else None
    return Maps(_downsample(cleaned.cloud(), voxel, labels=False), ground_truth, n_accumulated, n_dropped,
                n_ignored, n_unlabeled)
