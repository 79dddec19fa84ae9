"""Intervals on a suite's numbers: every cell's IoU_MOS with its block-bootstrap interval, and
paired differences between cells scored on the same scans.

All cells of a suite run over the same scans, so they share one set of resamples
(:func:`~mos4d_bench.scoring.bootstrap.resample_weights` over the suite's sequences): every
interval and every difference is computed on the same draws, which is what makes the
differences paired.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from mos4d_bench.scoring.bootstrap import Bootstrap, interval, paired_difference, resample_weights, resampled_iou
from mos4d_bench.scoring.records import TABLE_COUNTS, TABLE_EXACT
from mos4d_bench.suites.census import CensusError
from mos4d_bench.suites.files import slug
from mos4d_bench.suites.restore import RESTORED_COUNTS
from mos4d_bench.suites.spec import Cell, Suite


def scan_counts(cell_dir: str | Path, sequences: list[str]) -> pd.DataFrame | None:
    """One row per scored scan of a cell: sequence, scan_index, tp/union final and online; None if incomplete.

    From the sequences' ``per_scan.csv``, else from the counts of a cell restored from a committed
    table (:mod:`mos4d_bench.suites.restore`).
    """
    restored = Path(cell_dir) / RESTORED_COUNTS
    if restored.is_file() and not all((Path(cell_dir) / f"seq_{slug(n)}" / "per_scan.csv").is_file()
                                      for n in sequences):
        return pd.read_csv(restored, dtype={"sequence": str})
    frames = []
    for name in sequences:
        path = Path(cell_dir) / f"seq_{slug(name)}" / "per_scan.csv"
        if not path.is_file():
            return None
        frames.append(counts_of(pd.read_csv(path), name))
    return pd.concat(frames, ignore_index=True) if frames else None


def counts_of(rows: pd.DataFrame, sequence: str) -> pd.DataFrame:
    """A run's ``per_scan.csv`` rows as the per-scan counts a table commits (:data:`COUNT_COLUMNS` and
    :data:`EXACT_COLUMNS`)."""
    union = {f"union_{m}": rows[f"tp_{m}"] + rows[f"fp_{m}"] + rows[f"fn_{m}"] for m in ("final", "online")}
    frame = pd.DataFrame({"sequence": sequence, "scan_index": rows["scan_index"], **union,
                          **{c: rows[c] for c in ("tp_final", "tp_online", *EXACT_COLUMNS)}})
    return frame[[*COUNT_COLUMNS, *EXACT_COLUMNS]]


@dataclass
class SuiteScans:
    """The per-scan counts of a suite's cells, and the resamples they share."""

    sequences: list[str]
    boot: Bootstrap
    counts: dict[str, pd.DataFrame] = field(default_factory=dict)
    census: pd.DataFrame | None = None  # n_moving, n_static per scan, in the counts' order (set_census)
    _weights: np.ndarray | None = None
    _index: pd.MultiIndex | None = None

    def add(self, cell_id: str, cell_dir: str | Path) -> bool:
        """Add a cell's counts from its run folder; False when incomplete or not on the suite's scans."""
        found = scan_counts(cell_dir, self.sequences)
        return found is not None and self.add_counts(cell_id, found)

    def arrays(self, cell_id: str, mode: str = "final") -> tuple[np.ndarray, np.ndarray]:
        frame = self.counts[cell_id]
        return frame[f"tp_{mode}"].to_numpy(), frame[f"union_{mode}"].to_numpy()

    def interval(self, cell_id: str, mode: str = "final") -> tuple[float, float, float]:
        return interval(*self.arrays(cell_id, mode), self._weights, self.boot.level)

    def resampled(self, cell_id: str, mode: str = "final") -> np.ndarray:
        """(resamples,) IoU_MOS of the cell on each of the suite's resamples (NaN where a union is empty)."""
        return resampled_iou(*self.arrays(cell_id, mode), self._weights)

    def difference(self, a: str, b: str, mode: str = "final") -> tuple[float, float, float]:
        """IoU of ``a`` minus IoU of ``b``, with its paired interval."""
        return paired_difference(self.arrays(a, mode), self.arrays(b, mode), self._weights, self.boot.level)

    def set_census(self, table: pd.DataFrame | None) -> bool:
        """Take the suite's label census (:mod:`mos4d_bench.suites.census`); False when it lacks a scan.

        Raises :class:`~mos4d_bench.suites.census.CensusError` when a cell's counts contradict it:
        every cell's TP + FN is the moving points counted (exactly, where the table keeps FN), and no
        union is smaller than them. That is what makes ``FP = union - n_moving`` safe on old tables.
        """
        if table is None or self._index is None:
            return False
        table = table.set_index(["sequence", "scan_index"])
        if not self._index.isin(table.index).all():
            return False
        census = table.loc[self._index].reset_index()
        moving = census["n_moving"].to_numpy(np.int64)
        for cell, frame in self.counts.items():
            for mode in ("final", "online"):
                short = frame[f"union_{mode}"].to_numpy(np.int64) < moving
                fn = frame.get(f"fn_{mode}")
                if fn is not None and fn.notna().all():
                    short |= frame[f"tp_{mode}"].to_numpy(np.int64) + fn.to_numpy(np.int64) != moving
                if short.any():
                    k = int(np.flatnonzero(short)[0])
                    raise CensusError(f"cell {cell}: {int(short.sum())} scan(s) whose {mode} counts do not fit the "
                                      f"label census (first: sequence {census['sequence'].iloc[k]} scan "
                                      f"{census['scan_index'].iloc[k]}, {moving[k]} moving points counted)")
        self.census = census
        return True

    def fp_arrays(self, cell_id: str, mode: str = "final") -> tuple[np.ndarray, np.ndarray]:
        """(FP, static points) per scan: FP is the union less the moving points (TP + FN)."""
        assert self.census is not None, "set_census first"
        union = self.counts[cell_id][f"union_{mode}"].to_numpy(np.int64)
        return union - self.census["n_moving"].to_numpy(np.int64), self.census["n_static"].to_numpy(np.int64)

    def fp_interval(self, cell_id: str, mode: str = "final") -> tuple[float, float, float]:
        """``fp_static_share`` (static points marked moving) with its interval, on the suite's resamples."""
        return interval(*self.fp_arrays(cell_id, mode), self._weights, self.boot.level)

    @property
    def n_scans(self) -> int:
        return 0 if self._index is None else len(self._index)

    def add_counts(self, cell_id: str, found: pd.DataFrame) -> bool:
        """Like :meth:`add`, from a cell's counts already read (a committed ``NAME.scans.csv.gz``)."""
        found = found[[*COUNT_COLUMNS, *(c for c in EXACT_COLUMNS if c in found)]].reset_index(drop=True)
        index = pd.MultiIndex.from_frame(found[["sequence", "scan_index"]])
        if self._index is None:
            self._index = index
            lengths = [int((found["sequence"] == s).sum()) for s in self.sequences]
            self._weights = resample_weights(lengths, self.boot.block, self.boot.resamples, self.boot.seed)
        elif not index.equals(self._index):
            return False
        self.counts[cell_id] = found
        return True

    def write(self, path: str | Path) -> Path:
        """Every cell's per-scan counts in one gzipped CSV (byte-stable: no time stamp in the gzip header).

        Committed beside a suite's table, they let a clone judge the claims' paired intervals
        again without the runs (:func:`read_scans`).
        """
        frames = [frame.assign(cell=cell)[["cell", *frame.columns]] for cell, frame in self.counts.items()]
        table = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=["cell", *COUNT_COLUMNS])
        # Cells restored from a table written before the exact counts were kept lack them: empty, not 12.0.
        table = table.astype({c: "Int64" for c in EXACT_COLUMNS if c in table})
        table.to_csv(path, index=False, compression={"method": "gzip", "mtime": 0})
        return Path(path)


# The per-scan counts a table commits (mos4d_bench.scoring.records): the exact ones are kept since
# revalidation by behaviour compares them scan by scan; tables committed before lack them.
COUNT_COLUMNS, EXACT_COLUMNS = TABLE_COUNTS, TABLE_EXACT


def read_scans(suite: Suite, path: str | Path) -> SuiteScans:
    """The :class:`SuiteScans` a committed ``NAME.scans.csv.gz`` holds (same resamples as when it was written)."""
    scans = SuiteScans(list(suite.dataset.sequences), suite.report.bootstrap)
    table = pd.read_csv(path, dtype={"sequence": str, "cell": str})
    for cell, frame in table.groupby("cell", sort=False):
        scans.add_counts(str(cell), frame)
    return scans


def suite_scans(suite: Suite, cells: list[Cell], ok: set[str]) -> SuiteScans:
    """The per-scan counts of the suite's cells whose ids are in ``ok`` (intervals: its ``[report] bootstrap``)."""
    scans = SuiteScans(list(suite.dataset.sequences), suite.report.bootstrap)
    for cell in cells:
        if cell.id in ok:
            scans.add(cell.id, cell.dir)
    return scans


FP_SHARE = {"final": "fp_static_share", "online": "fp_static_share_online"}  # the board's columns


def add_intervals(board: pd.DataFrame, scans: SuiteScans) -> pd.DataFrame:
    """``iou_final_lo/hi`` and ``iou_online_lo/hi`` columns for every cell with per-scan counts; with a
    label census, ``fp_static_share`` and ``fp_static_share_online`` (each with ``_lo``/``_hi``) too."""
    board = board.copy()
    for mode in ("final", "online"):
        lo, hi = [], []
        for cell in board["cell"]:
            if cell in scans.counts:
                _, a, b = scans.interval(cell, mode)
                lo.append(a)
                hi.append(b)
            else:
                lo.append(np.nan)
                hi.append(np.nan)
        board[f"iou_{mode}_lo"], board[f"iou_{mode}_hi"] = lo, hi
    # A restored row carries the shares of its committed table: they are made again here, from the census.
    board = board.drop(columns=[n + e for n in FP_SHARE.values() for e in ("", "_lo", "_hi") if n + e in board])
    if scans.census is None:
        return board
    at = list(board.columns).index("iou_online") + 1 if "iou_online" in board else len(board.columns)
    for mode, name in FP_SHARE.items():
        found = [scans.fp_interval(c, mode) if c in scans.counts else (np.nan,) * 3 for c in board["cell"]]
        for k, suffix in enumerate(("", "_lo", "_hi")):
            board.insert(min(at, len(board.columns)), name + suffix, [f[k] for f in found])
            at += 1
    return board
