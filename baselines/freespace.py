"""``freespace``: a ray-casting map cleaner (Octomap-style), no network: what passes through a voxel empties it.

Every scan casts a ray from the sensor to each of its points (one ray per occupied voxel) through a
voxel map. The voxel a ray ends in counts a *hit*, every voxel it passes through a *miss* (each at most
once per scan, a hit winning over a miss as in Octomap's ``computeUpdate``). A voxel is *free* when its
Octomap log-odds are below 0.5 probability, ``hits * logit(p_hit) + misses * logit(p_miss) < 0``, after
at least ``min_pass`` misses.

- Online: a point is moving when its voxel is already free before the scan is inserted (it appeared
  where rays used to pass: something moved into empty space).
- Final: ``horizon`` scans later (or at the end of the sequence) a scan is revised: a point is also
  moving when, since its scan, at least ``min_pass`` later scans passed through its voxel and the
  voxel's counts since then (its own hit included) are free: the trail a moving object leaves behind.

Rays are sampled at half-voxel steps (a few voxels clipped at their corners are missed, never one
a ray does not reach) and stop ``margin`` before their end point, so that a ray grazing the surface
it ends on does not empty it. Points within ``ground_tolerance`` of the lowest point of their
``ground_cell`` column (the ground, almost) are hits but cast no ray: rays to the ground meet it at
grazing angles and would empty the ground in front of them; 0 casts every ray. (DynamicMap_Benchmark's
"Octomap w G" fits a ground plane instead, casts rays to its points without marking their ends
occupied, and keeps every ground point in its map.)

Defaults, and why:

- ``voxel=0.4`` m: a car spans 10 x 4 voxels, so its trail is many voxels wide; 0.1-0.2 m (Octomap's
  usual resolution) multiplies the ray samples by 2-4 and leaves far voxels without hits in most scans.
- ``min_pass=2``: one pass-through can be a single grazing ray or a stray return beyond a surface; two
  scans must agree.
- ``p_hit=0.7, p_miss=0.4``: Octomap's defaults (a hit outweighs two misses).
- ``max_range=50`` m: points farther away are neither inserted nor cast (DynamicMap's KITTI ground truth
  stops at 50 m; far rays are sparse and graze everything).
- ``margin=0.8`` m (two voxels) before each end point.
- ``horizon=10`` scans (1 s at 10 Hz): long enough for the sensor to see through a passing car's trail.
- ``ground_cell=2`` m, ``ground_tolerance=0.1`` m: chosen on the synthetic validation sequence 08 (scans
  0-39, IoU_MOS): 0.70, against 0.61 at 0.15, 0.51 at 0.3, 0.69 at 0.05 and 0.63 casting every ray.

The map is a fixed grid of ``(2 max_range / voxel)^2 x (25 m / voxel)`` cells (power-of-two sides)
addressed modulo its size, each cell tagged with the voxel it holds: memory stays bounded over any
sequence, and a voxel is forgotten when one about a window away claims its cell. Labels depend on
every scan since ``reset`` (``context = None``).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from mos4d_bench.baselines.sceneflow import ground_mask
from mos4d_bench.method import Method, SequenceInfo
from mos4d_bench.types import StepOutput

CHUNK = 1 << 20  # ray samples per batch: bounds the temporaries of one scan


def _bits(n: float) -> int:
    """log2 of the power of two at or above ``n`` (at least 4)."""
    return max(4, int(np.ceil(np.log2(max(n, 1.0)))))


class VoxelRing:
    """Hit and miss counts of voxels in a grid addressed modulo its size, each cell tagged with its voxel."""

    def __init__(self, voxel: float, extent_xy: float, extent_z: float) -> None:
        self.voxel = float(voxel)
        self.bits = (_bits(extent_xy / voxel), _bits(extent_xy / voxel), _bits(extent_z / voxel))
        size = 1 << sum(self.bits)
        self.tag = np.full(size, -1, np.int32)
        self.hits = np.zeros(size, np.int32)
        self.misses = np.zeros(size, np.int32)
        self._mark = np.zeros(size, bool)

    def address(self, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cell index and tag of each point's voxel (the tag: its voxel's wrap counts, 10 bits per axis)."""
        key = np.floor(xyz / self.voxel).astype(np.int64)
        bx, by, bz = self.bits
        cell = ((key[:, 0] & ((1 << bx) - 1)) << (by + bz)) | ((key[:, 1] & ((1 << by) - 1)) << bz) \
            | (key[:, 2] & ((1 << bz) - 1))
        tag = ((key[:, 0] >> bx) & 1023) << 20 | ((key[:, 1] >> by) & 1023) << 10 | ((key[:, 2] >> bz) & 1023)
        return cell, tag.astype(np.int32)

    def counts(self, cell: np.ndarray, tag: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(held, hits, misses): whether each cell still holds that voxel, and its counts (0 where not)."""
        held = self.tag[cell] == tag
        return held, np.where(held, self.hits[cell], 0), np.where(held, self.misses[cell], 0)

    def _claim(self, cell: np.ndarray, tag: np.ndarray) -> None:
        stale = self.tag[cell] != tag
        if stale.any():
            lost = cell[stale]
            self.tag[lost], self.hits[lost], self.misses[lost] = tag[stale], 0, 0

    def insert(self, hit: tuple[np.ndarray, np.ndarray], passed: tuple[np.ndarray, np.ndarray]) -> None:
        """One scan: each cell in ``hit`` counts one hit, each other cell in ``passed`` one miss."""
        self._claim(*hit)
        self._claim(*passed)
        self._mark[hit[0]] = True
        free = passed[0][~self._mark[passed[0]]]
        self._mark[hit[0]] = False
        self.misses[free] += 1  # repeated indices count once: one miss per scan
        self.hits[hit[0]] += 1


def ray_samples(origin: np.ndarray, ends: np.ndarray, step: float, margin: float):
    """Batches of points every ``step`` m along each ray from ``origin``, stopping ``margin`` before its end."""
    offset = ends - origin
    length = np.linalg.norm(offset, axis=1)
    unit = offset / np.maximum(length, 1e-9)[:, None]
    n = np.maximum(np.ceil((length - margin) / step - 0.5), 0).astype(np.int64)  # (k + 1/2) step < length - margin
    last = np.cumsum(n)
    start = 0
    while start < len(n):
        stop = min(len(n), int(np.searchsorted(last, (last[start - 1] if start else 0) + CHUNK, "right")) + 1)
        counts = n[start:stop]
        ray = np.repeat(np.arange(start, stop), counts)
        first = np.cumsum(counts) - counts
        k = np.arange(len(ray)) - np.repeat(first, counts)
        yield origin + unit[ray] * ((k + 0.5) * step)[:, None]
        start = stop


@dataclass
class _Pending:
    index: int
    cell: np.ndarray
    tag: np.ndarray
    hits: np.ndarray
    misses: np.ndarray
    online: np.ndarray


class FreeSpaceMethod(Method):
    """Free-space ray casting through a voxel map (see the module docstring for the rule and defaults).

    Args:
        voxel: voxel side (m).
        min_pass: scans that must pass through a voxel before its points are moving.
        p_hit, p_miss: Octomap's hit and miss probabilities.
        max_range: points farther from the sensor are neither inserted nor cast (m).
        margin: rays stop this far before their end point (m).
        horizon: scans after which a scan's labels are final (0: online only).
        ground_cell, ground_tolerance: ground points cast no ray (m; tolerance 0 casts every ray).
    """

    name = "freespace"
    needs_poses = True
    context = None  # the map holds every scan since reset

    def __init__(self, voxel: float = 0.4, min_pass: int = 2, p_hit: float = 0.7, p_miss: float = 0.4,
                 max_range: float = 50.0, margin: float = 0.8, horizon: int = 10, ground_cell: float = 2.0,
                 ground_tolerance: float = 0.1) -> None:
        if voxel <= 0 or max_range <= 0 or margin < 0 or ground_cell <= 0 or ground_tolerance < 0:
            raise ValueError("freespace: voxel, max_range and ground_cell must be > 0, margin and "
                             "ground_tolerance >= 0")
        if not (0.5 < p_hit < 1 and 0 < p_miss < 0.5):
            raise ValueError(f"freespace: need 0.5 < p_hit < 1 and 0 < p_miss < 0.5, got {p_hit}, {p_miss}")
        if int(min_pass) < 1 or int(horizon) < 0:
            raise ValueError("freespace: min_pass must be >= 1 and horizon >= 0")
        self.voxel, self.min_pass, self.p_hit, self.p_miss = float(voxel), int(min_pass), float(p_hit), float(p_miss)
        self.max_range, self.margin, self.horizon = float(max_range), float(margin), int(horizon)
        self.ground_cell, self.ground_tolerance = float(ground_cell), float(ground_tolerance)
        self.l_hit = float(np.log(p_hit / (1 - p_hit)))
        self.l_miss = float(np.log(p_miss / (1 - p_miss)))
        self.grid: VoxelRing | None = None
        self._pending: deque[_Pending] = deque()

    def params(self) -> dict[str, Any]:
        return {"voxel": self.voxel, "min_pass": self.min_pass, "p_hit": self.p_hit, "p_miss": self.p_miss,
                "max_range": self.max_range, "margin": self.margin, "horizon": self.horizon,
                "ground_cell": self.ground_cell, "ground_tolerance": self.ground_tolerance}

    def reset(self, info: SequenceInfo) -> None:
        self.grid = VoxelRing(self.voxel, 2 * self.max_range + 2 * self.voxel, 25.0)
        self._pending = deque()

    def free(self, hits: np.ndarray, misses: np.ndarray) -> np.ndarray:
        """Voxels passed at least ``min_pass`` times whose log-odds say free."""
        return (misses >= self.min_pass) & (hits * self.l_hit + misses * self.l_miss < 0)

    def step(self, observation: dict[str, Any]) -> StepOutput:
        if self.grid is None:
            raise RuntimeError("freespace: step() before reset()")
        points = np.asarray(observation["points"], dtype=np.float64)[:, :3]
        pose = np.asarray(observation["pose"], dtype=np.float64)
        world = points @ pose[:3, :3].T + pose[:3, 3]
        cell, tag = self.grid.address(world)
        _, hits, misses = self.grid.counts(cell, tag)
        online = self.free(hits, misses)
        self._insert(points, world, cell, tag, pose[:3, 3])
        held, hits, misses = self.grid.counts(cell, tag)
        self._pending.append(_Pending(int(observation["scan_index"]), cell, tag, hits, misses, online))
        revisions = {}
        if self.horizon and len(self._pending) > self.horizon:
            old = self._pending.popleft()
            revisions[old.index] = self._final(old)
        elif not self.horizon:
            self._pending.clear()
        return StepOutput(online.astype(np.float32), revisions)

    def flush(self) -> dict[int, np.ndarray]:
        out = {p.index: self._final(p) for p in self._pending}
        self._pending.clear()
        return out

    def _insert(self, points: np.ndarray, world: np.ndarray, cell: np.ndarray, tag: np.ndarray,
                origin: np.ndarray) -> None:
        inside = np.linalg.norm(points, axis=1) <= self.max_range
        hit = (cell[inside], tag[inside])
        cast = inside.copy()
        if self.ground_tolerance > 0 and inside.any():
            cast[inside] = ~ground_mask(points[inside], self.ground_cell, self.ground_tolerance)
        # One ray per voxel the scan ends in: a voxel's points give nearly the same ray.
        _, first = np.unique(cell[cast], return_index=True)
        ends = world[cast][first]
        cells, tags = [], []
        for samples in ray_samples(origin, ends, self.voxel / 2, self.margin):
            c, t = self.grid.address(samples)
            cells.append(c)
            tags.append(t)
        passed = (np.concatenate(cells), np.concatenate(tags)) if cells else \
            (np.zeros(0, np.int64), np.zeros(0, np.int32))
        self.grid.insert(hit, passed)

    def _final(self, p: _Pending) -> np.ndarray:
        held, hits, misses = self.grid.counts(p.cell, p.tag)
        held &= (hits >= p.hits) & (misses >= p.misses)  # else the cell was lost and claimed again since
        emptied = held & self.free(hits - p.hits + 1, misses - p.misses)
        return (p.online | emptied).astype(np.float32)
