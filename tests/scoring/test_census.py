"""The label census counts exactly the points the scorer counts, so FP = union - n_moving on any table."""

import numpy as np
import pytest

from mos4d_bench.scoring.census import CensusCapture, count_labels, fp_share_figures
from mos4d_bench.scoring.scorer import Scorer
from mos4d_bench.types import Scan


def edge_scan(seed):
    """Points on and around the range edges (float32), labels moving / static / ignored."""
    rng = np.random.default_rng(seed)
    n = 3000
    radius = rng.choice([0.0, 2.5, 10.0, 20.0, 35.0, 49.999, 50.0, 50.001], n) + rng.normal(0, 1e-3, n) * (
        rng.random(n) < 0.5)
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    points = (direction * radius[:, None]).astype(np.float32)
    labels = rng.choice(np.array([-1, 0, 1], np.int8), n, p=[0.1, 0.7, 0.2])
    return points, labels


@pytest.mark.parametrize("min_range,max_range", [(0.0, float("inf")), (2.5, 50.0), (0.0, 35.0), (10.0, 49.999)])
def test_census_counts_what_the_scorer_counts_at_the_range_edges(min_range, max_range):
    for seed in range(3):
        points, labels = edge_scan(seed)
        scorer = Scorer(min_range, max_range)
        scorer.add_scan(Scan(0, 0.0, points, np.eye(4), labels=labels))
        # Everything marked moving: TP + FN are the moving points, FP every static one.
        counts = scorer.score_online(0, np.ones(len(points), bool)).counts
        census = count_labels(points, labels, min_range, max_range)
        assert census.n_moving == counts.tp + counts.fn
        assert census.n_static == counts.fp
        assert sum(census.static_by_range) == census.n_static
        by_range = scorer._count(scorer.pending[0], np.ones(len(points), bool))[1]["range_m"][:, 1]
        assert tuple(int(v) for v in by_range) == census.static_by_range


def test_an_unlabelled_scan_counts_nothing():
    census = count_labels(np.zeros((5, 3), np.float32), None)
    assert (census.n_moving, census.n_static) == (0, 0)


def test_the_capture_counts_every_stepped_scan_and_passes_the_calls_on():
    seen = []

    class Other:
        def stepped(self, index, points, labels):
            seen.append(("stepped", index))

        def finalized(self, index, moving):
            seen.append(("finalized", index))

    capture = CensusCapture(max_range=50.0, then=Other())
    points, labels = edge_scan(0)
    capture.stepped(7, points, labels)
    capture.finalized(7, np.zeros(len(points), bool))
    assert capture.rows[0]["scan_index"] == 7
    assert capture.rows[0]["n_static"] == count_labels(points, labels, 0.0, 50.0).n_static
    assert seen == [("stepped", 7), ("finalized", 7)]


def test_fp_share_figures_are_a_ratio_of_sums_with_an_interval_around_it():
    fp = np.array([0, 10, 0, 30, 5, 5, 0, 0])
    static = np.array([100, 100, 100, 100, 100, 100, 100, 100])
    figures = fp_share_figures({"final": fp, "online": fp * 2}, static, [8], block=2, resamples=500, level=0.95)
    assert figures["fp_static_share"] == pytest.approx(50 / 800)
    assert figures["fp_static_share_online"] == pytest.approx(100 / 800)
    lo, hi = figures["fp_static_share_ci"]
    assert lo <= 50 / 800 <= hi and lo < hi
    none = fp_share_figures({"final": fp, "online": fp}, np.zeros(8, int), [8], block=2, resamples=10, level=0.95)
    assert none["fp_static_share"] is None and none["n_static"] == 0
