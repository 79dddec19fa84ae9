"""The label census of a scan: how many moving and static labelled points the evaluation counts.

A method's false alarms on static structure are its FP over the static points it could have
marked: ``fp_static_share = FP / n_static``. The scorer counts FP; the denominator depends on the
labels and the evaluation range only, never on a method, so it is counted here, once per scan,
with the scorer's own range test (:class:`~mos4d_bench.scoring.scorer.Scorer`: float32 squared
ranges, ``min_range <= r < max_range``) so that ``n_moving`` equals TP + FN of every method
scored on the same scan. A census is what lets every committed table gain ``fp_static_share``
without running a method again: ``FP = union - n_moving`` per scan.

>>> import numpy as np
>>> pts = np.array([[1, 0, 0], [5, 0, 0], [20, 0, 0], [60, 0, 0]], np.float32)
>>> count_labels(pts, np.array([1, 0, 0, -1], np.int8), max_range=50.0)
ScanCensus(n_moving=1, n_static=2, static_by_range=(1, 0, 1, 0, 0))
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mos4d_bench.scoring.bootstrap import interval, resample_weights
from mos4d_bench.scoring.confusion import BREAKDOWNS
from mos4d_bench.types import MOVING, RANGE_BINS, STATIC

RANGE_NAMES = tuple(BREAKDOWNS["range_m"])  # "0-10m", ..., ">50m": the scorer's range bins
_EDGES_SQ = np.asarray(RANGE_BINS[1:-1], dtype=np.float32) ** 2


@dataclass(frozen=True)
class ScanCensus:
    """One scan's labelled points inside the evaluation range; ``static_by_range`` follows :data:`RANGE_NAMES`."""

    n_moving: int
    n_static: int
    static_by_range: tuple[int, ...]


def count_labels(points: np.ndarray, labels: np.ndarray | None, min_range: float = 0.0,
                 max_range: float = float("inf")) -> ScanCensus:
    """Moving and static points (labels 1 and 0; -1 is ignored) with ``min_range <= r < max_range``.

    An unlabelled scan counts nothing, as the scorer scores nothing on it.
    """
    if labels is None:
        return ScanCensus(0, 0, (0,) * len(RANGE_NAMES))
    xyz = np.asarray(points)[:, :3]
    x, y, z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    r2 = x * x + y * y + z * z  # the scorer's arithmetic (float32 for float32 scans), so edges agree
    keep = np.ones(len(labels), bool)
    if min_range > 0.0 or np.isfinite(max_range):
        keep = (r2 >= min_range**2) & (r2 < max_range**2)
    static = keep & (labels == STATIC)
    bins = np.zeros(int(static.sum()), np.int64)
    for edge in _EDGES_SQ:
        bins += r2[static] >= edge
    by_range = np.bincount(bins, minlength=len(RANGE_NAMES))
    return ScanCensus(int((keep & (labels == MOVING)).sum()), int(static.sum()), tuple(int(v) for v in by_range))


def census_row(index: int, census: ScanCensus) -> dict[str, int]:
    """One row of a census table: ``scan_index``, ``n_moving``, ``n_static`` and ``n_static_<bin>``."""
    return {"scan_index": index, "n_moving": census.n_moving, "n_static": census.n_static,
            **{f"n_static_{name}": n for name, n in zip(RANGE_NAMES, census.static_by_range)}}


def fp_static_share(fp: float, n_static: float) -> float | None:
    """FP over the static points counted; None when the scans hold no static point."""
    return float(fp) / float(n_static) if n_static else None


class CensusCapture:
    """A runner ``capture`` that counts every stepped scan's labels (``run`` writes them to ``census.csv``).

    It sees the scans the runner steps, so the census is of exactly the scans scored, in the same pass.
    """

    def __init__(self, min_range: float = 0.0, max_range: float = float("inf"), then: object = None) -> None:
        self.min_range, self.max_range = float(min_range), float(max_range)
        self.then = then  # another capture (run --plot's) that sees the same calls
        self.rows: list[dict[str, int]] = []

    def stepped(self, index: int, points: np.ndarray, labels: np.ndarray | None) -> None:
        self.rows.append(census_row(index, count_labels(points, labels, self.min_range, self.max_range)))
        if self.then is not None:
            self.then.stepped(index, points, labels)

    def finalized(self, index: int, moving: np.ndarray) -> None:
        if self.then is not None:
            self.then.finalized(index, moving)


def fp_share_figures(fp: dict[str, np.ndarray], n_static: np.ndarray, lengths: list[int],
                     block: int, resamples: int, level: float, seed: int = 0) -> dict[str, Any]:
    """``fp_static_share`` and ``fp_static_share_online`` of a run, each with its ``_ci`` (circular block
    bootstrap over its scans, as every IoU interval is made); ``fp`` maps ``final``/``online`` to FP per scan."""
    weights = resample_weights(lengths, block, resamples, seed)
    out: dict[str, Any] = {}
    for mode, name in (("final", "fp_static_share"), ("online", "fp_static_share_online")):
        point, lo, hi = interval(fp[mode], n_static, weights, level)
        known = bool(np.asarray(n_static).sum())
        out[name] = point if known else None
        out[f"{name}_ci"] = [lo, hi] if known else None
    out["n_static"] = int(np.asarray(n_static).sum())
    return out
