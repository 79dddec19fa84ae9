"""DynamicMap_Benchmark's map scores: SA, DA, AA and HA of a cleaned map against a labelled ground-truth map.

Definitions (KTH-RPL/DynamicMap_Benchmark, ``scripts/cpp/export_eval_pcd.cpp`` and
``scripts/py/eval/evaluate_all.py``; written anew here):

1. Every ground-truth map point (label 0 static, 1 dynamic) looks up its nearest point of the cleaned
   map; when that one is farther than the match distance (DynamicMap's ``min_dis_cnt_as_same``,
   0.05 m in its scripts: half the 0.1 m resolution of the voxel methods it compares), the point counts
   as removed (estimated label 1), else as kept (0). A cleaned map without points removed everything.
2. ``SA`` = kept static / static, ``DA`` = removed dynamic / dynamic, in percent;
   ``AA = sqrt(SA * DA)``, ``HA = 2 SA DA / (SA + DA)``.

Downsampling (``scripts/cpp/extract_gtcloud.cpp``, optional there and off in the benchmark's own
tables): a PCL voxel grid (one point per occupied voxel of side ``voxel``, at the centroid of its
points) whose points take the label of the original point nearest to them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

DEFAULT_MATCH = 0.05


def voxel_downsample(xyz: np.ndarray, voxel: float, values: dict[str, np.ndarray] | None = None,
                     labels: np.ndarray | None = None) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray | None]:
    """PCL's ``VoxelGrid``: the centroid of the points of each voxel (and the mean of each of ``values``);
    ``labels``: each centroid takes the label of the input point nearest to it (DynamicMap's rule).

    Returns (centroids float32 (K, 3), {name: means}, labels of the centroids or None).
    """
    xyz = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
    values = values or {}
    if not len(xyz):
        return xyz.astype(np.float32), {k: np.asarray(v)[:0] for k, v in values.items()}, \
            None if labels is None else np.asarray(labels)[:0]
    key = np.floor(xyz / float(voxel)).astype(np.int64)
    _, group, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    group = group.reshape(-1)

    def mean(column: np.ndarray) -> np.ndarray:
        return np.bincount(group, weights=column, minlength=len(count)) / count

    centroids = np.stack([mean(xyz[:, k]) for k in range(3)], axis=1)
    means = {name: mean(np.asarray(v, dtype=np.float64)).astype(np.float32) for name, v in values.items()}
    nearest = None
    if labels is not None:
        nearest = np.asarray(labels)[cKDTree(xyz).query(centroids)[1]]
    return centroids.astype(np.float32), means, nearest


def removed(gt_xyz: np.ndarray, cleaned_xyz: np.ndarray, match: float = DEFAULT_MATCH) -> np.ndarray:
    """Per ground-truth point: True when no cleaned-map point lies within ``match`` m (the estimated label 1
    of DynamicMap's ``*_exportGT.pcd``)."""
    gt_xyz = np.asarray(gt_xyz, dtype=np.float64).reshape(-1, 3)
    cleaned_xyz = np.asarray(cleaned_xyz, dtype=np.float64).reshape(-1, 3)
    if not len(cleaned_xyz):
        return np.ones(len(gt_xyz), bool)
    if not len(gt_xyz):
        return np.zeros(0, bool)
    distance, _ = cKDTree(cleaned_xyz).query(gt_xyz, k=1)
    return distance > float(match)


def removed_where_dropped(gt_xyz: np.ndarray, dropped: np.ndarray, cleaned_xyz: np.ndarray,
                          match: float = DEFAULT_MATCH) -> np.ndarray:
    """:func:`removed` for a ground-truth map whose points the method kept are in the cleaned map as they are
    (the same float32 coordinates: no voxel grid), so only the ``dropped`` ones need looking up.

    A kept point lies at distance 0 from itself: kept. A dropped one looks up its nearest cleaned point
    among those in its cell or the 26 around it (cells of side >= 2 ``match``, so none within ``match`` is
    missed, rounding included): the flags are :func:`removed`'s, at the cost of the dropped points and one
    pass over the map instead of a k-d tree of the whole map.
    """
    gt_xyz = np.asarray(gt_xyz).reshape(-1, 3)
    cleaned_xyz = np.asarray(cleaned_xyz).reshape(-1, 3)
    out = np.zeros(len(gt_xyz), bool)
    query = np.flatnonzero(np.asarray(dropped, bool))
    if not len(query) or not len(cleaned_xyz):
        out[query] = True
        return out
    side = max(2 * float(match), 0.2)
    points = gt_xyz[query].astype(np.float64)
    cells_q = np.floor(points / side).astype(np.int64)
    cells_c = np.floor(cleaned_xyz * np.float32(1 / side)).astype(np.int64)
    base = np.minimum(cells_q.min(0), cells_c.min(0)) - 1
    span = np.maximum(cells_q.max(0), cells_c.max(0)) - base + 2
    if (span >= 1 << 21).any():  # too far apart for a packed key: the whole map
        out[query] = removed(points, cleaned_xyz, match)
        return out
    cells_q -= base
    cells_c -= base
    around = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)], np.int64)
    near = np.unique(_packed(np.unique(cells_q, axis=0)[:, None, :] + around[None]))
    keys = _packed(cells_c)
    at = np.minimum(np.searchsorted(near, keys), len(near) - 1)
    candidates = cleaned_xyz[near[at] == keys].astype(np.float64)
    if not len(candidates):
        out[query] = True
        return out
    distance, _ = cKDTree(candidates, balanced_tree=False, compact_nodes=False).query(points, k=1)
    out[query] = distance > float(match)
    return out


def _packed(cells: np.ndarray) -> np.ndarray:
    """Non-negative integer cells (..., 3) below 2**21 as one int64 each."""
    return (cells[..., 0] << 42) | (cells[..., 1] << 21) | cells[..., 2]


def percent(part: int, whole: int) -> float | None:
    return 100.0 * part / whole if whole else None


def map_scores(gt_labels: np.ndarray, gt_removed: np.ndarray) -> dict[str, Any]:
    """SA, DA, AA, HA (percent; None where the ground truth has no point of that kind) and their counts."""
    gt_labels = np.asarray(gt_labels).reshape(-1)
    gt_removed = np.asarray(gt_removed, dtype=bool).reshape(-1)
    if len(gt_labels) != len(gt_removed):
        raise ValueError(f"{len(gt_labels)} ground-truth labels but {len(gt_removed)} removal flags")
    dynamic = gt_labels == 1
    n_dynamic = int(np.count_nonzero(dynamic))
    n_static = len(gt_labels) - n_dynamic
    kept_static = int(np.count_nonzero(~dynamic & ~gt_removed))
    removed_dynamic = int(np.count_nonzero(dynamic & gt_removed))
    sa, da = percent(kept_static, n_static), percent(removed_dynamic, n_dynamic)
    aa = ha = None
    if sa is not None and da is not None:
        aa = math.sqrt(sa * da)
        ha = 2 * sa * da / (sa + da) if sa + da > 0 else 0.0
    return {"SA": sa, "DA": da, "AA": aa, "HA": ha, "n_gt_static": n_static, "n_gt_dynamic": n_dynamic,
            "n_static_kept": kept_static, "n_dynamic_removed": removed_dynamic}
