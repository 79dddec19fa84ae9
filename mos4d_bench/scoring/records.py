"""The per-scan record: one scored scan as ``per_scan.csv`` holds it, defined once.

The runner writes it, :func:`mos4d_bench.results.per_scan` reads it back (with the sequence),
and a suite table commits the counts of it that intervals and revalidation need
(:data:`TABLE_COUNTS`, :data:`TABLE_EXACT`, :mod:`mos4d_bench.suites.intervals`).

>>> r = ScanRecord(3, 100, True, 4, 1, 2, 4 / 7, 5, 0, 1, 5 / 6, 12.5)
>>> ScanRecord.columns()[:3], r.csv_row()[-2:]
(['scan_index', 'n_points', 'labeled'], ['0.833333', '12.5000'])
"""

from __future__ import annotations

from dataclasses import astuple, dataclass, fields
from typing import Any


@dataclass(frozen=True)
class ScanRecord:
    """A scan's TP / FP / FN of the moving class online (at its own step) and final (its last revision)."""

    scan_index: int
    n_points: int
    labeled: bool
    tp_online: int
    fp_online: int
    fn_online: int
    iou_online: float
    tp_final: int
    fp_final: int
    fn_final: int
    iou_final: float
    latency_ms: float | None  # None: stepped by no timed call (imported labels)

    @classmethod
    def columns(cls) -> list[str]:
        """``per_scan.csv``'s header."""
        return [f.name for f in fields(cls)]

    @classmethod
    def of(cls, finalized: dict[str, Any], latency_ms: float | None) -> ScanRecord:
        """From one entry of the env's ``info["finalized"]`` (its final counts are ``tp``/``fp``/``fn``/``iou``)."""
        return cls(finalized["scan_index"], finalized["n_points"], bool(finalized["labeled"]),
                   finalized["tp_online"], finalized["fp_online"], finalized["fn_online"], finalized["iou_online"],
                   finalized["tp"], finalized["fp"], finalized["fn"], finalized["iou"], latency_ms)

    def csv_row(self) -> list[Any]:
        """The row as written: IoUs to 6 decimals, latency to 4 (empty when not timed), labeled as 0/1."""
        row = list(astuple(self))
        row[2] = int(self.labeled)
        row[6], row[10] = f"{self.iou_online:.6f}", f"{self.iou_final:.6f}"
        row[11] = "" if self.latency_ms is None else f"{self.latency_ms:.4f}"
        return row


# What per_scan() returns: the record without its IoUs (they are ratios of the counts), with the sequence.
PER_SCAN_TABLE = ["sequence", *(c for c in ScanRecord.columns() if not c.startswith("iou_"))]
# What a suite table commits per scan and cell: TP and TP + FP + FN, final and online (the intervals'
# resampled ratios), and the counts revalidation compares exactly (tables before them lack these).
TABLE_COUNTS = ("sequence", "scan_index", "tp_final", "union_final", "tp_online", "union_online")
TABLE_EXACT = ("n_points", "fp_final", "fn_final", "fp_online", "fn_online")
