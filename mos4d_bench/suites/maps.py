"""A map-scored suite's units: each cell's per-unit map counts, the SA/DA/AA/HA they give, and their intervals.

A suite with ``[maps]`` scores every sequence of every cell as maps of ``block`` consecutive scans
(:mod:`mos4d_bench.maps.units`); each such map is a *unit*, one row of ``CELL/seq_XX/map_units.csv``.
Every build commits all cells' unit rows beside the table (``NAME.maps.csv.gz``), so the table and its
intervals are made again from them without running anything, as IoU's are from ``NAME.scans.csv.gz``.

- SA and DA are ratios of sums over units: kept static / static and removed dynamic / dynamic points of
  all the suite's maps together, as IoU_MOS sums its counts over scans (a unit with few dynamic points
  weighs little, rather than as much as one that a street full of cars crosses); AA = sqrt(SA DA) and
  HA = 2 SA DA / (SA + DA) are derived from them, as DynamicMap_Benchmark derives them for a map.
- Intervals: units are resampled with replacement within each sequence (the circular block bootstrap of
  :mod:`mos4d_bench.scoring.bootstrap` with blocks of one unit: a unit is ``block`` scans, already longer
  than the 20-scan blocks of the IoU intervals); each resample's SA and DA are its sums' ratios, and its AA
  and HA derived from those, so every interval is a percentile interval of the same resamples, shared by
  all cells (paired).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mos4d_bench.maps.units import COUNTS, UNIT_COLUMNS, UNITS, FinalLabels, evaluate_sequence
from mos4d_bench.scoring.bootstrap import Bootstrap, resample_weights
from mos4d_bench.suites.files import slug
from mos4d_bench.suites.spec import Cell, Suite

RESTORED_UNITS = "map_units.csv.gz"  # a cell restored from a committed table: its units
UNITS_SUFFIX = ".maps.csv.gz"  # every cell's units, committed beside the suite's table
SCORES = ("SA", "DA", "AA", "HA")
FRAME_COLUMNS = ("sequence", *UNIT_COLUMNS)
# What a row shows of its maps: the scores, and how many ground-truth map points of each kind.
FIGURES = (*SCORES, "n_map_units", "n_gt_static", "n_gt_dynamic", "n_static_kept", "n_static_removed",
           "n_dynamic_removed", "n_dynamic_kept")


def evaluate(cell: Cell, seq: Any, labels: FinalLabels, seq_dir: str | Path) -> dict[str, Any]:
    """Score one sequence of a map-scored cell from its run's final labels (what its summary records)."""
    ev = cell.evaluation
    max_range = float("inf") if ev.max_range is None else float(ev.max_range)
    return evaluate_sequence(seq, labels, seq_dir, cell.maps.block, cell.maps.match, ev.min_range, max_range)


def unit_counts(cell_dir: str | Path, sequences: list[str]) -> pd.DataFrame | None:
    """One row per unit of a cell (``sequence`` first), from its sequences' ``map_units.csv``, else from a
    restored cell's ``map_units.csv.gz``; None when a sequence has none."""
    cell_dir = Path(cell_dir)
    files = [cell_dir / f"seq_{slug(n)}" / UNITS for n in sequences]
    if not all(f.is_file() for f in files):
        restored = cell_dir / RESTORED_UNITS
        return pd.read_csv(restored, dtype={"sequence": str}) if restored.is_file() else None
    frames = [pd.read_csv(f).assign(sequence=n) for f, n in zip(files, sequences)]
    return pd.concat(frames, ignore_index=True)[list(FRAME_COLUMNS)] if frames else None


def scores(static: float, kept: float, dynamic: float, removed: float) -> dict[str, float | None]:
    """SA, DA (percent; None without points of that kind), AA and HA from summed counts."""
    sa = 100.0 * kept / static if static else None
    da = 100.0 * removed / dynamic if dynamic else None
    if sa is None or da is None:
        return {"SA": sa, "DA": da, "AA": None, "HA": None}
    return {"SA": sa, "DA": da, "AA": math.sqrt(sa * da), "HA": 2 * sa * da / (sa + da) if sa + da else 0.0}


def figures(frame: pd.DataFrame) -> dict[str, Any]:
    """A cell's map columns from its units: the scores and the number of map points of each kind."""
    total = {k: int(frame[k].sum()) for k in COUNTS}
    static, dynamic = total["n_gt_static"], total["n_gt_dynamic"]
    kept, removed = total["n_static_kept"], total["n_dynamic_removed"]
    return {**scores(static, kept, dynamic, removed), "n_map_units": len(frame), "n_gt_static": static,
            "n_gt_dynamic": dynamic, "n_static_kept": kept, "n_static_removed": static - kept,
            "n_dynamic_removed": removed, "n_dynamic_kept": dynamic - removed}


def cell_maps(cell: Cell) -> dict[str, Any]:
    """A finished map-scored cell's sums over its units (its summary's ``maps``); raises when a unit file is missing."""
    frame = unit_counts(cell.folder, cell.sequences)
    if frame is None:
        raise RuntimeError(f"cell {cell.id}: a sequence has no {UNITS}")
    return {**figures(frame), **cell.maps.to_dict()}


class SuiteMaps:
    """The unit counts of a suite's cells, and the resamples of units they share."""

    def __init__(self, sequences: list[str], boot: Bootstrap) -> None:
        self.sequences, self.boot = list(sequences), boot
        self.counts: dict[str, pd.DataFrame] = {}
        self._index: pd.MultiIndex | None = None
        self._weights: np.ndarray | None = None

    def add(self, cell_id: str, cell_dir: str | Path) -> bool:
        found = unit_counts(cell_dir, self.sequences)
        return found is not None and self.add_counts(cell_id, found)

    def add_counts(self, cell_id: str, found: pd.DataFrame) -> bool:
        """Add a cell's units; False when they are not the units of the cells added before."""
        found = found[list(FRAME_COLUMNS)].reset_index(drop=True)
        index = pd.MultiIndex.from_frame(found[["sequence", "unit", "first_scan", "last_scan"]].astype(str))
        if self._index is None:
            self._index = index
            lengths = [int((found["sequence"] == s).sum()) for s in self.sequences]
            self._weights = resample_weights(lengths, 1, self.boot.resamples, self.boot.seed)
        elif not index.equals(self._index):
            return False
        self.counts[cell_id] = found
        return True

    @property
    def n_units(self) -> int:
        return 0 if self._index is None else len(self._index)

    def interval(self, cell_id: str) -> dict[str, tuple[float, float]]:
        """Each score's percentile interval over the shared resamples (NaN where a resample has none)."""
        frame, w = self.counts[cell_id], self._weights
        sums = {k: w @ frame[k].to_numpy(np.float64) for k in ("n_gt_static", "n_static_kept", "n_gt_dynamic",
                                                                "n_dynamic_removed")}
        with np.errstate(invalid="ignore", divide="ignore"):
            sa = np.where(sums["n_gt_static"] > 0, 100 * sums["n_static_kept"] / sums["n_gt_static"], np.nan)
            da = np.where(sums["n_gt_dynamic"] > 0, 100 * sums["n_dynamic_removed"] / sums["n_gt_dynamic"], np.nan)
            drawn = {"SA": sa, "DA": da, "AA": np.sqrt(sa * da),
                     "HA": np.where(sa + da > 0, 2 * sa * da / (sa + da), 0.0)}
        tail = 50 * (1 - self.boot.level)
        out = {}
        for name, values in drawn.items():
            values = values[np.isfinite(values)]
            out[name] = (tuple(float(v) for v in np.percentile(values, [tail, 100 - tail]))
                         if len(values) else (math.nan, math.nan))
        return out

    def describe(self) -> str:
        return (f"{self.boot.level:.0%} bootstrap over maps: the {self.n_units} units (maps of consecutive scans) "
                f"resampled with replacement within each sequence, {self.boot.resamples} resamples shared by all "
                "cells; SA and DA ratios of sums over units, AA and HA derived from them in each resample")

    def write(self, path: str | Path) -> Path:
        """Every cell's units in one gzipped CSV (byte-stable)."""
        frames = [frame.assign(cell=cell)[["cell", *FRAME_COLUMNS]] for cell, frame in self.counts.items()]
        table = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=["cell", *FRAME_COLUMNS])
        table.to_csv(path, index=False, compression={"method": "gzip", "mtime": 0})
        return Path(path)


def read_units(path: str | Path) -> dict[str, pd.DataFrame]:
    """A committed ``NAME.maps.csv.gz``, per cell (empty when there is none)."""
    if not Path(path).is_file():
        return {}
    table = pd.read_csv(path, dtype={"sequence": str, "cell": str})
    return {str(c): f.drop(columns="cell").reset_index(drop=True) for c, f in table.groupby("cell", sort=False)}


def suite_maps(suite: Suite, cells: list[Cell], ok: set[str]) -> SuiteMaps:
    """The unit counts of the suite's cells whose ids are in ``ok``."""
    found = SuiteMaps(list(suite.dataset.sequences), suite.report.bootstrap)
    for cell in cells:
        if cell.id in ok:
            found.add(cell.id, cell.dir)
    return found


def add_map_intervals(board: pd.DataFrame, maps: SuiteMaps) -> pd.DataFrame:
    """``SA_lo``, ``SA_hi``, ... for every cell with unit counts."""
    board = board.copy()
    bounds = {cell: maps.interval(cell) for cell in board["cell"] if cell in maps.counts}
    for name in SCORES:
        for end, at in (("lo", 0), ("hi", 1)):
            board[f"{name}_{end}"] = [bounds[c][name][at] if c in bounds else np.nan for c in board["cell"]]
    return board


def same_units(cell: Cell, units: pd.DataFrame | None) -> bool:
    """The committed units cover the cell's sequences in order."""
    return units is not None and list(dict.fromkeys(units["sequence"].astype(str))) == list(cell.sequences)
