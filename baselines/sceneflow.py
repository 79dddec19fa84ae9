"""``sceneflow``: the scene-flow-threshold baseline: a point moves when its flow is fast.

The previous scan's KD-tree is kept; each new scan is moved into the previous sensor
frame with the poses (ego-motion compensation), and every point's flow is its offset to
the nearest previous point. Nearest neighbours confuse sampling with motion: LiDAR rings
slide over the ground as the sensor moves, and sparse far surfaces have large gaps, so
static points get large "flows". With ``refine`` (default) the flow of object-sized
clusters is re-estimated by a rigid ICP fit per cluster, ground points (near the lowest
point of their 2 m cell) and building-sized clusters are taken as static. A point is
moving when its speed, using the scans' timestamps, exceeds ``v_th`` m/s. The LiDAR-MOS
benchmark's entry of this kind scored 4.8 % IoU_MOS on SemanticKITTI.

``v_th`` is chosen on validation data only: ``suites/sceneflow-vth-val-v1.toml`` sweeps it on the
synthetic validation sequence 08 over the test suites' evaluation range (0-50 m), and its best
cell is the default here: 2.0 m/s on world version 4 (``leaderboard/sceneflow-vth-val-v1.md``;
the earlier 1.0 m/s came with the first version of this baseline, before any sweep was kept).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from mos4d_bench.method import Method, SequenceInfo
from mos4d_bench.types import StepOutput


def rigid_fit(src: np.ndarray, dst: np.ndarray, cluster: np.ndarray, n: int, weight: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rotations (n, 3, 3) and translations (n, 3) mapping ``src`` to ``dst``
    for every cluster at once (Kabsch with per-point weights, 0 for outliers)."""
    w = np.bincount(cluster, weights=weight, minlength=n)
    safe = np.maximum(w, 1e-9)[:, None]
    cs = np.stack([np.bincount(cluster, weights=weight * src[:, k], minlength=n) for k in range(3)], 1) / safe
    cd = np.stack([np.bincount(cluster, weights=weight * dst[:, k], minlength=n) for k in range(3)], 1) / safe
    a, b = src - cs[cluster], dst - cd[cluster]
    cov = np.empty((n, 3, 3))
    for i in range(3):
        for j in range(3):
            cov[:, i, j] = np.bincount(cluster, weights=weight * a[:, i] * b[:, j], minlength=n)
    u, _, vt = np.linalg.svd(cov)
    # Flip the last axis where the best orthogonal fit is a reflection.
    sign = np.sign(np.linalg.det(np.einsum("nji,nkj->nik", vt, u)))
    vt[:, 2] *= np.where(sign == 0, 1.0, sign)[:, None]
    rot = np.einsum("nji,nkj->nik", vt, u)
    return rot, cd - np.einsum("nij,nj->ni", rot, cs)


def ground_mask(points: np.ndarray, cell: float, tolerance: float) -> np.ndarray:
    """Points within ``tolerance`` m of the lowest point of their ``cell`` x ``cell`` m column."""
    ij = np.floor(points[:, :2] / cell).astype(np.int64)
    ij -= ij.min(0)
    flat = ij[:, 0] * (ij[:, 1].max() + 1) + ij[:, 1]
    lowest = np.full(flat.max() + 1, np.inf)
    np.minimum.at(lowest, flat, points[:, 2])
    return points[:, 2] < lowest[flat] + tolerance


def bev_clusters(points: np.ndarray, cell: float) -> tuple[np.ndarray, int]:
    """Connected components of occupied ``cell`` m bird's-eye-view cells (8-connected)."""
    ij = np.floor(points[:, :2] / cell).astype(np.int64)
    ij -= ij.min(0)
    grid = np.zeros(ij.max(0) + 1, dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True
    labels, n = ndimage.label(grid, structure=np.ones((3, 3), bool))
    return labels[ij[:, 0], ij[:, 1]] - 1, n


class SceneFlowMethod(Method):
    """Nearest-neighbour scene flow after ego-motion compensation, thresholded by speed.

    Args:
        v_th: speed threshold (m/s); the score is ``speed / (speed + v_th)``, 0.5 at ``v_th``.
        refine: re-estimate flow per cluster by rigid ICP; ground and large clusters static.
        cluster_cell: bird's-eye-view cell size (m) of the clustering.
        ground_cell, ground_tolerance: ground test (m).
        max_extent: clusters wider than this (m) are structure, not objects.
        min_points: smaller clusters keep their per-point flow.
        icp_iterations, max_correspondence: ICP settings (m).
        icp_points: at most this many points per cluster enter the ICP.
        workers: KD-tree query threads.
    """

    name = "sceneflow"
    needs_poses = True

    def __init__(self, v_th: float = 2.0, refine: bool = True, cluster_cell: float = 0.5, ground_cell: float = 2.0,
                 ground_tolerance: float = 0.3, max_extent: float = 15.0, min_points: int = 10,
                 icp_iterations: int = 5, max_correspondence: float = 2.0, icp_points: int = 200,
                 workers: int = 1) -> None:
        self.v_th = float(v_th)
        self.refine = bool(refine)
        self.cluster_cell = float(cluster_cell)
        self.ground_cell = float(ground_cell)
        self.ground_tolerance = float(ground_tolerance)
        self.max_extent = float(max_extent)
        self.min_points = int(min_points)
        self.icp_iterations = int(icp_iterations)
        self.max_correspondence = float(max_correspondence)
        self.icp_points = max(3, int(icp_points))
        self.workers = int(workers)
        self.scan_period = 0.1
        self._prev: tuple[cKDTree, np.ndarray, np.ndarray, float] | None = None
        self.context = 1  # speeds against the scan before

    def params(self) -> dict[str, Any]:
        return {"v_th": self.v_th, "refine": self.refine, "cluster_cell": self.cluster_cell,
                "ground_cell": self.ground_cell, "ground_tolerance": self.ground_tolerance,
                "max_extent": self.max_extent, "min_points": self.min_points,
                "icp_iterations": self.icp_iterations, "max_correspondence": self.max_correspondence,
                "icp_points": self.icp_points}

    def reset(self, info: SequenceInfo) -> None:
        self.scan_period = info.scan_period or 0.1
        self._prev = None

    def speeds(self, observation: dict[str, Any]) -> np.ndarray:
        """(M,) speed estimate (m/s) of every point; 0 for the first scan of a sequence."""
        points = np.asarray(observation["points"], dtype=np.float64)[:, :3]
        pose = np.asarray(observation["pose"], dtype=np.float64)
        t = float(observation["timestamp"])
        # An unbalanced tree builds twice as fast and queries barely slower (scipy's own advice
        # for large point sets); each tree is built once and queried by the next scan.
        tree_now = cKDTree(points, balanced_tree=False, compact_nodes=False) if len(points) else None
        prev, self._prev = self._prev, (tree_now, points, pose, t)
        if prev is None or prev[0] is None or len(points) == 0:
            return np.zeros(len(points))
        tree, prev_points, prev_pose, prev_t = prev
        dt = t - prev_t if t > prev_t else self.scan_period
        to_prev = np.linalg.inv(prev_pose) @ pose
        # einsum, not @: BLAS threads make skinny (M, 3) x (3, 3) products slow and contended.
        moved = np.einsum("ij,nj->ni", to_prev[:3, :3], points) + to_prev[:3, 3]
        if not self.refine:
            return self._nearest_speed(tree, moved, dt)
        return self._refine(moved, tree, prev_points, dt)

    def _nearest_speed(self, tree: cKDTree, points: np.ndarray, dt: float) -> np.ndarray:
        dist, _ = tree.query(points, workers=self.workers)
        return dist / dt

    def step(self, observation: dict[str, Any]) -> StepOutput:
        speed = self.speeds(observation)
        return StepOutput(scores=(speed / (speed + self.v_th)).astype(np.float32))

    def _refine(self, moved: np.ndarray, tree: cKDTree, prev_points: np.ndarray, dt: float) -> np.ndarray:
        """Per-cluster speeds; only points outside ground, structure and fitted clusters need
        their own nearest neighbour, which keeps the step fast."""
        out = np.zeros(len(moved))
        ground = ground_mask(moved, self.ground_cell, self.ground_tolerance)
        objects = np.flatnonzero(~ground)
        if len(objects) == 0:
            return out
        src = moved[objects]
        cluster, n = bev_clusters(src, self.cluster_cell)
        size = np.bincount(cluster, minlength=n)
        lo = np.full((n, 2), np.inf)
        hi = np.full((n, 2), -np.inf)
        np.minimum.at(lo, cluster, src[:, :2])
        np.maximum.at(hi, cluster, src[:, :2])
        extent = (hi - lo).max(1)
        fit = (size >= self.min_points) & (extent <= self.max_extent)
        keep = fit[cluster]
        small = ~keep & (extent[cluster] <= self.max_extent)
        if small.any():
            out[objects[small]] = self._nearest_speed(tree, src[small], dt)
        if not keep.any():
            return out
        # Renumber the fitted clusters 0..k-1 so that the per-cluster arrays stay small.
        ids = np.cumsum(fit) - 1
        c_all = ids[cluster[keep]]  # the fitted cluster of each kept point
        k = int(fit.sum())
        # ICP on an evenly strided subset of at most icp_points per cluster: a rigid motion
        # is fixed by far fewer points, and the queries are most of the step's time.
        order = np.argsort(c_all, kind="stable")
        counts = np.bincount(c_all, minlength=k)
        rank = np.empty(len(c_all), np.int64)
        rank[order] = np.arange(len(c_all)) - np.repeat(np.cumsum(counts) - counts, counts)
        stride = np.maximum(1, -(-counts // self.icp_points))
        sample = rank % stride[c_all] == 0
        c, p = c_all[sample], src[keep][sample]
        rot, trans = np.repeat(np.eye(3)[None], k, 0), np.zeros((k, 3))
        for _ in range(self.icp_iterations):
            cur = np.einsum("nij,nj->ni", rot[c], p) + trans[c]
            d, nn = tree.query(cur, distance_upper_bound=self.max_correspondence, workers=self.workers)
            inlier = np.isfinite(d)
            target = prev_points[np.minimum(nn, len(prev_points) - 1)]
            rot, trans = rigid_fit(p, target, c, k, inlier.astype(np.float64))
        # A cluster's speed is how far the fit moves its centroid between the two scans.
        n_c = np.maximum(np.bincount(c, minlength=k), 1)[:, None]
        centroid = np.stack([np.bincount(c, weights=p[:, j], minlength=k) for j in range(3)], 1) / n_c
        shift = np.linalg.norm(np.einsum("nij,nj->ni", rot, centroid) + trans - centroid, axis=1)
        # Where too few points found a partner, the fit says nothing: keep the per-point flow.
        inlier_share = np.bincount(c, weights=inlier, minlength=k) / n_c[:, 0]
        good = inlier_share[c_all] >= 0.5
        fitted = objects[keep]
        out[fitted[good]] = shift[c_all][good] / dt
        if not good.all():
            out[fitted[~good]] = self._nearest_speed(tree, src[keep][~good], dt)
        return out


def sweep_v_th(sequence, thresholds: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0, 3.0, 5.0), min_range: float = 0.0,
               max_range: float = float("inf"), **params: Any) -> dict[float, float]:
    """IoU_MOS of every threshold on a labelled sequence, estimating the speeds only once.

    Scores ``speed / (speed + v_th)`` cross 0.5 exactly at ``v_th``, so this is the IoU that
    ``sceneflow:v_th=...`` would get from the runner with the same evaluation range (all scans
    count, the first one static). The recorded choice is ``suites/sceneflow-vth-val-v1.toml``.
    """
    method = SceneFlowMethod(**params)
    method.reset(SequenceInfo(sequence.name, len(sequence), sequence.scan_period, sequence.has_poses))
    counts = np.zeros((len(thresholds), 3), np.int64)
    for scan in sequence:
        speed = method.speeds({"points": scan.points4(), "pose": scan.pose, "timestamp": scan.timestamp})
        x, y, z = scan.points[:, 0], scan.points[:, 1], scan.points[:, 2]
        r2 = x * x + y * y + z * z  # as the scorer computes it
        keep = (scan.labels >= 0) & (r2 >= min_range**2) & (r2 < max_range**2)
        moving, speed = scan.labels[keep] == 1, speed[keep]
        for k, v in enumerate(thresholds):
            pred = speed > v
            counts[k] += [(pred & moving).sum(), (pred & ~moving).sum(), (~pred & moving).sum()]
    return {float(v): float(tp / max(tp + fp + fn, 1)) for v, (tp, fp, fn) in zip(thresholds, counts)}
