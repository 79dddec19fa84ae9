"""Claim (iv), beyond the paper: does Table I's ranking of the shipped methods hold on real scans?

Spearman's rank correlation of the non-oracle methods' final IoU_MOS on the synthetic suite that
serves ``state-of-the-art`` and on a real suite serving ``real-ranking`` (``real-sample-v1``), with
an interval from both suites' block resamples (drawn independently, paired by index). The real
suite chooses nothing: every prior, threshold and model was fixed on synthetic validation data.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from mos4d_bench.report.evidence import Evidence, _ok, _suite_for
from mos4d_bench.scoring.bootstrap import verdict
from mos4d_bench.suites.intervals import SuiteScans


def _spearman(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rank correlation of the columns' order in each row of ``a`` and ``b`` ((R, M) each; ties share ranks)."""
    ra = pd.DataFrame(a).rank(axis=1).to_numpy(dtype=float, copy=True)
    rb = pd.DataFrame(b).rank(axis=1).to_numpy(dtype=float, copy=True)
    ra -= ra.mean(axis=1, keepdims=True)
    rb -= rb.mean(axis=1, keepdims=True)
    den = np.sqrt((ra**2).sum(axis=1) * (rb**2).sum(axis=1))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, (ra * rb).sum(axis=1) / den, np.nan)


def rank_agreement(synthetic: str, real: str, rows: dict[str, pd.DataFrame], scans: dict[str, SuiteScans],
                   level: float) -> dict[str, Any]:
    """The verdict on two suites' finished non-oracle rows (``rows``, by suite stem): the rank correlation of
    their final IoU_MOS over the methods both ran, its interval and the two IoUs of each method."""
    rows = {stem: r.drop_duplicates("method").set_index("method") for stem, r in rows.items()}
    methods = sorted(set(rows[synthetic].index) & set(rows[real].index))
    if len(methods) < 3:
        return {"verdict": "not run", "source": real,
                "numbers": f"{len(methods)} method(s) finished on both {synthetic} and {real}; a ranking needs 3"}
    iou = {s: np.array([[float(rows[s].loc[m, "iou_final"]) for m in methods]]) for s in (synthetic, real)}
    point = _spearman(iou[synthetic], iou[real])[0]
    text = ", ".join(f"{m} {rows[synthetic].loc[m, 'iou_final']:.3f} -> {rows[real].loc[m, 'iou_final']:.3f}"
                     for m in methods)
    cells = {s: [rows[s].loc[m, "cell"] for m in methods] for s in (synthetic, real)}
    if any(s not in scans or not all(c in scans[s].counts for c in cells[s]) for s in (synthetic, real)):
        return {"verdict": "inconclusive", "source": real,
                "numbers": f"Spearman {point:+.3f} over {len(methods)} methods (no per-scan counts: no interval); "
                           f"{text}"}
    draws = [np.stack([scans[s].resampled(c) for c in cells[s]], axis=1) for s in (synthetic, real)]
    n = min(len(d) for d in draws)
    rho = _spearman(draws[0][:n], draws[1][:n])
    lo, hi = (float(v) for v in np.nanpercentile(rho, [50 * (1 - level), 50 * (1 + level)]))
    return {"verdict": verdict(lo, hi), "source": real,
            "numbers": (f"Spearman rank correlation {point:+.3f} [{lo:+.3f}, {hi:+.3f}] over {len(methods)} methods "
                        f"({synthetic} -> {real}, final IoU_MOS): {text}")}


def claim_real_ranking(ev: Evidence) -> dict[str, Any]:
    """(iv): Table I's ranking against a real suite's (:mod:`mos4d_bench.report.real_ranking`)."""
    (synthetic, why), real = _suite_for(ev, "state-of-the-art"), next(iter(ev.serving("real-ranking")), None)
    if synthetic is None or real is None:
        return {"verdict": "not run", "source": None, "numbers": why or NO_REAL}
    rows = {stem: _ok(ev.boards[stem]) for stem in (synthetic, real)}
    rows = {stem: r[~r["oracle"].astype(bool)] for stem, r in rows.items()}  # methods, not upper bounds
    return rank_agreement(synthetic, real, rows, ev.scans, ev.reports[real].bootstrap.level)


NO_REAL = ("no real suite in this leaderboard (real-sample-v1 needs its data: "
           "`mos4d-bench leaderboard --suites real-sample-v1 --data ROOT`)")
