"""Intervals on IoU_MOS: a circular block bootstrap over scans, paired across methods.

IoU_MOS is a ratio of sums over scans, and neighbouring scans see the same objects, so
scans are resampled in blocks of consecutive scans (within each sequence) rather than one
by one; a resample's IoU is its summed TP over its summed TP + FP + FN. Two methods scored
on the same scans are compared with the *same* resamples (paired), so the interval of their
difference excludes what the scans have in common.

Blocks wrap round the end of their sequence (Politis and Romano's circular block bootstrap):
every scan is drawn equally often. Without the wrap (the moving-block bootstrap) a sequence's
first and last ``block - 1`` scans are drawn less often than its middle, which biases short
sequences badly: on a real 40-scan sequence whose first half scored 0.46 and second 0.31, the
interval came out [0.14, 0.38] around an IoU of 0.41.

>>> import numpy as np
>>> w = resample_weights([6], block=2, resamples=200, seed=0)
>>> w.shape, bool((w.sum(axis=1) == 6).all())
((200, 6), True)
>>> tp, union = np.array([1, 1, 1, 1, 1, 1]), np.array([2, 2, 2, 2, 2, 2])
>>> interval(tp, union, w)
(0.5, 0.5, 0.5)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

BLOCK = 20  # scans: 2 s at 10 Hz, longer than a typical object's pass through the near field
RESAMPLES = 2000
LEVEL = 0.95


@dataclass(frozen=True)
class Bootstrap:
    """How intervals are made (written beside every interval)."""

    block: int = BLOCK
    resamples: int = RESAMPLES
    level: float = LEVEL
    seed: int = 0

    def describe(self) -> str:
        return (f"{self.level:.0%} circular block bootstrap over scans: blocks of {self.block} consecutive scans "
                f"within each sequence (wrapping round its end), {self.resamples} resamples, paired across methods")


def resample_weights(lengths: list[int], block: int = BLOCK, resamples: int = RESAMPLES, seed: int = 0) -> np.ndarray:
    """(resamples, sum(lengths)) counts: how often each scan appears in each resample.

    Each sequence of n scans is rebuilt from ceil(n / block) blocks whose starts are drawn
    uniformly from its n scans, a block running on past the last scan to the first (the whole
    sequence when n <= block), then cut to n scans, so every resample has the size of the data
    and every scan the same chance to be drawn.
    """
    rng = np.random.default_rng(seed)
    columns = []
    for n in lengths:
        weights = np.zeros((resamples, n), np.int32)
        if n == 0:
            columns.append(weights)
            continue
        size = min(block, n)
        k = -(-n // size)
        starts = rng.integers(0, n, size=(resamples, k))
        picked = ((starts[:, :, None] + np.arange(size)[None, None, :]) % n).reshape(resamples, -1)[:, :n]
        rows = np.repeat(np.arange(resamples), n)
        np.add.at(weights, (rows, picked.ravel()), 1)
        columns.append(weights)
    return np.concatenate(columns, axis=1) if columns else np.zeros((resamples, 0), np.int32)


def resampled_iou(tp: np.ndarray, union: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(resamples,) IoU of each resample; NaN where a resample has an empty union."""
    num = weights @ np.asarray(tp, np.float64)
    den = weights @ np.asarray(union, np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / den, np.nan)


def _bounds(values: np.ndarray, level: float) -> tuple[float, float]:
    values = values[np.isfinite(values)]
    if not len(values):
        return float("nan"), float("nan")
    lo, hi = np.percentile(values, [50 * (1 - level), 50 * (1 + level)])
    return float(lo), float(hi)


def interval(tp: np.ndarray, union: np.ndarray, weights: np.ndarray,
             level: float = LEVEL) -> tuple[float, float, float]:
    """(IoU on the data, lower, upper bound) of the percentile interval."""
    total = float(np.sum(union))
    point = float(np.sum(tp)) / total if total else float("nan")
    lo, hi = _bounds(resampled_iou(tp, union, weights), level)
    return point, lo, hi


def paired_difference(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray], weights: np.ndarray,
                      level: float = LEVEL) -> tuple[float, float, float]:
    """(IoU_a - IoU_b on the data, lower, upper bound), both scored on the same resamples."""
    point = _ratio(*a) - _ratio(*b)
    diff = resampled_iou(*a, weights) - resampled_iou(*b, weights)
    lo, hi = _bounds(diff, level)
    return point, lo, hi


def _ratio(tp: np.ndarray, union: np.ndarray) -> float:
    total = float(np.sum(union))
    return float(np.sum(tp)) / total if total else float("nan")


def verdict(lo: float, hi: float) -> str:
    """``holds`` when the difference's interval lies above zero, ``does not hold`` below, else ``inconclusive``."""
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return "inconclusive"
    if lo > 0:
        return "holds"
    if hi < 0:
        return "does not hold"
    return "inconclusive"
