"""A suite cell's sequence as maps: blocks of consecutive scans, each one map, scored from the method's final labels.

A suite with a ``[maps]`` section (``suites/map-cleaning-v1.toml``) runs each sequence exactly as every
other suite does, the runner handing each scan's *final* labels to :class:`FinalLabels` (its ``capture``:
nothing is written, nothing timed changes), and then evaluates the sequence as maps
(:func:`evaluate_sequence`): positions ``0:block``, ``block:2 block``, ... (the last block may be shorter)
are each accumulated in the world frame into a ground-truth map (every labelled point within range, static
or dynamic) and a cleaned map (every point within range the method left static), and scored as
KTH-RPL/DynamicMap_Benchmark scores a cleaned map (:mod:`mos4d_bench.maps.metrics`: a ground-truth point is
kept when a cleaned point lies within ``match``). A block is one *unit*: its counts (static and dynamic
ground-truth points, how many of each were kept or removed) are one row of ``seq_XX/map_units.csv``, from
which the suite's table, SA/DA as ratios of sums over units, and its intervals (units resampled) are made.
``seq_XX/map_views.npz`` keeps each unit's bird's-eye picture as pixels (:func:`view_pixels`).

Only what is in this package (and what it imports) decides these numbers, so its modules are the ``maps``
part of such a cell's fingerprint (:func:`mos4d_bench.suites.identity.cell_fingerprint`).
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mos4d_bench.datasets import Sequence
from mos4d_bench.maps.accumulate import world_points
from mos4d_bench.maps.metrics import removed_where_dropped
from mos4d_bench.types import Scan

UNITS = "map_units.csv"  # per sequence folder: one row per unit
VIEWS = "map_views.npz"  # per sequence folder: every unit's bird's-eye pixels
COUNTS = ("n_gt_static", "n_gt_dynamic", "n_static_kept", "n_dynamic_removed", "n_cleaned_points",
          "n_accumulated_points", "n_dropped_as_moving", "n_ignored_points")
UNIT_COLUMNS = ("unit", "first_scan", "last_scan", "n_scans", *COUNTS)
VIEW_RESOLUTION = 0.1  # m per pixel of a bird's-eye picture
# A ground-truth map point's kind, as the picture colours it.
STATIC_KEPT, STATIC_REMOVED, DYNAMIC_REMOVED, DYNAMIC_KEPT = 0, 1, 2, 3
KINDS = {STATIC_KEPT: "static, kept", STATIC_REMOVED: "static, wrongly removed",
         DYNAMIC_REMOVED: "dynamic, removed", DYNAMIC_KEPT: "dynamic, wrongly kept"}


class FinalLabels:
    """A runner ``capture`` that keeps every scan's final labels (bit-packed: 14 kB per 114k-point scan)."""

    def __init__(self) -> None:
        self._packed: dict[int, tuple[np.ndarray, int]] = {}

    def stepped(self, index: int, points: np.ndarray, labels: np.ndarray | None) -> None:
        pass

    def finalized(self, index: int, moving: np.ndarray) -> None:
        mask = np.asarray(moving).astype(bool)
        self._packed[int(index)] = (np.packbits(mask), len(mask))

    def __contains__(self, index: int) -> bool:  # no __len__: the runner tests a capture for truth
        return int(index) in self._packed

    def moving(self, scan: Scan) -> np.ndarray:
        """The final labels of ``scan`` (True: moving), one per point of the scan."""
        index = int(scan.index)
        if index not in self._packed:
            raise ValueError(f"no final labels of scan {index}: the run did not finalise it")
        packed, n = self._packed[index]
        if n != len(scan):
            raise ValueError(f"scan {index}: {n} final labels for {len(scan)} points")
        return np.unpackbits(packed, count=n).astype(bool)


def blocks(n_scans: int, block: int) -> list[tuple[int, int]]:
    """The units' positions ``(start, stop)``: consecutive blocks of ``block`` scans, the last one shorter."""
    if block < 1:
        raise ValueError(f"a map unit needs at least one scan, got block = {block}")
    return [(start, min(start + block, n_scans)) for start in range(0, n_scans, block)]


@dataclass
class UnitMaps:
    """One unit's maps: the ground-truth points (float32 world xyz, dynamic or not, dropped by the method or
    not), the cleaned map's points, the counts of what went where, and the sensor's path."""

    gt_xyz: np.ndarray
    gt_dynamic: np.ndarray
    gt_dropped: np.ndarray
    cleaned_xyz: np.ndarray
    first_scan: int
    last_scan: int
    n_scans: int
    n_accumulated: int
    n_dropped: int
    n_ignored: int
    trajectory: np.ndarray  # (n_scans, 2) sensor x, y


def accumulate_unit(seq: Sequence, moving: Callable[[Scan], np.ndarray], min_range: float = 0.0,
                    max_range: float = float("inf")) -> UnitMaps:
    """Accumulate every scan of ``seq`` (points from ``min_range`` to below ``max_range`` m of the sensor)."""
    if not seq.has_poses:
        raise ValueError(f"sequence {seq.name} has no poses: its scans cannot be put into one map")
    gt, dynamic, dropped, cleaned, path, indices = [], [], [], [], [], []
    n_accumulated = n_dropped = n_ignored = 0
    for scan in seq:
        points = np.asarray(scan.points, dtype=np.float64)
        distance = np.linalg.norm(points, axis=1)
        inside = np.isfinite(points).all(1) & (distance >= min_range) & (distance < max_range)
        drop = np.asarray(moving(scan), bool)
        world = world_points(scan).astype(np.float32)
        cleaned.append(world[inside & ~drop])
        n_accumulated += int(np.count_nonzero(inside))
        n_dropped += int(np.count_nonzero(inside & drop))
        if scan.labels is not None:
            labelled = inside & (scan.labels >= 0)
            n_ignored += int(np.count_nonzero(inside & ~labelled))
            gt.append(world[labelled])
            dynamic.append(scan.labels[labelled] == 1)
            dropped.append(drop[labelled])
        path.append(np.asarray(scan.pose, np.float64)[:2, 3])
        indices.append(int(scan.index))

    def joined(parts: list[np.ndarray], shape: tuple[int, ...], dtype: Any) -> np.ndarray:
        return np.concatenate(parts) if parts else np.zeros(shape, dtype)

    return UnitMaps(joined(gt, (0, 3), np.float32), joined(dynamic, (0,), bool), joined(dropped, (0,), bool),
                    joined(cleaned, (0, 3), np.float32), indices[0], indices[-1], len(indices), n_accumulated,
                    n_dropped, n_ignored, np.asarray(path, np.float32).reshape(-1, 2))


def score_unit(maps: UnitMaps, match: float) -> tuple[dict[str, int], np.ndarray]:
    """(the unit's counts, per ground-truth point: removed) -- DynamicMap's rule, :func:`removed_where_dropped`."""
    gone = removed_where_dropped(maps.gt_xyz, maps.gt_dropped, maps.cleaned_xyz, match)
    static = ~maps.gt_dynamic
    counts = {"n_gt_static": int(np.count_nonzero(static)), "n_gt_dynamic": int(np.count_nonzero(maps.gt_dynamic)),
              "n_static_kept": int(np.count_nonzero(static & ~gone)),
              "n_dynamic_removed": int(np.count_nonzero(maps.gt_dynamic & gone)),
              "n_cleaned_points": len(maps.cleaned_xyz), "n_accumulated_points": maps.n_accumulated,
              "n_dropped_as_moving": maps.n_dropped, "n_ignored_points": maps.n_ignored}
    return counts, gone


def view_pixels(xyz: np.ndarray, dynamic: np.ndarray, gone: np.ndarray,
                resolution: float = VIEW_RESOLUTION) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A ground-truth map seen from above: the pixels (``floor(x / resolution)``, ``floor(y / resolution)``,
    int32) each kind of point (:data:`KINDS`) falls in, once per pixel and kind."""
    kind = np.where(np.asarray(dynamic, bool), np.where(gone, DYNAMIC_REMOVED, DYNAMIC_KEPT),
                    np.where(gone, STATIC_REMOVED, STATIC_KEPT)).astype(np.int64)
    if not len(kind):
        return np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros(0, np.uint8)
    pixel = np.floor(np.asarray(xyz, np.float64)[:, :2] / resolution).astype(np.int64)
    base = pixel.min(0)
    rel = pixel - base
    width = int(rel[:, 1].max()) + 1
    key = np.unique((rel[:, 0] * width + rel[:, 1]) * 4 + kind)
    cell, kinds = key // 4, key % 4
    return ((cell // width + base[0]).astype(np.int32), (cell % width + base[1]).astype(np.int32),
            kinds.astype(np.uint8))


def evaluate_sequence(seq: Sequence, labels: FinalLabels, out: str | Path, block: int, match: float,
                      min_range: float = 0.0, max_range: float = float("inf")) -> dict[str, Any]:
    """Score ``seq`` as maps of ``block`` scans from a run's final ``labels``; write ``out/map_units.csv`` and
    ``out/map_views.npz``; returns the sums over its units (what the sequence's summary records)."""
    wall, cpu = time.perf_counter(), time.process_time()
    out = Path(out)
    rows, views = [], {"unit": [], "x": [], "y": [], "kind": [], "path_unit": [], "path": []}
    for unit, (start, stop) in enumerate(blocks(len(seq), block)):
        maps = accumulate_unit(seq.slice(start, stop), labels.moving, min_range, max_range)
        counts, gone = score_unit(maps, match)
        rows.append({"unit": unit, "first_scan": maps.first_scan, "last_scan": maps.last_scan,
                     "n_scans": maps.n_scans, **counts})
        x, y, kind = view_pixels(maps.gt_xyz, maps.gt_dynamic, gone)
        for name, value in (("unit", np.full(len(x), unit, np.int32)), ("x", x), ("y", y), ("kind", kind),
                            ("path_unit", np.full(len(maps.trajectory), unit, np.int32)), ("path", maps.trajectory)):
            views[name].append(value)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / UNITS, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(UNIT_COLUMNS))
        writer.writeheader()
        writer.writerows(rows)
    np.savez_compressed(out / VIEWS, resolution=np.float64(VIEW_RESOLUTION),
                        **{k: np.concatenate(v) for k, v in views.items()})
    totals = {k: sum(r[k] for r in rows) for k in COUNTS}
    return {"units": len(rows), "block": int(block), "match_m": float(match), **totals,
            "wall_s": round(time.perf_counter() - wall, 3), "cpu_s": round(time.process_time() - cpu, 3)}
