"""The block bootstrap draws every scan equally often, so a short sequence's interval holds its IoU."""

import numpy as np

from mos4d_bench.scoring.bootstrap import interval, resample_weights


def test_every_scan_is_drawn_equally_often_edges_included():
    weights = resample_weights([40, 200], block=20, resamples=4000, seed=0)
    assert (weights.sum(axis=1) == 240).all()  # every resample has the data's size
    mean = weights.mean(axis=0)
    assert np.abs(mean - 1.0).max() < 0.08  # a non-wrapping block would draw the first scan 1/21 as often


def test_a_two_block_sequence_with_a_better_first_half_keeps_its_iou_inside_the_interval():
    # The layout the real sample showed: 40 scans, the first 20 at IoU ~0.46, the last 20 at ~0.31.
    tp = np.r_[np.full(20, 46), np.full(20, 31)]
    union = np.full(40, 100)
    point, lo, hi = interval(tp, union, resample_weights([40], block=20, resamples=2000, seed=0))
    assert lo <= point <= hi and point == 0.385
