"""sceneflow: ego-motion-compensated nearest-neighbour flow, per-cluster rigid refinement, speed threshold."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mos4d_bench.baselines.sceneflow import SceneFlowMethod, bev_clusters, ground_mask, rigid_fit
from mos4d_bench.datasets import open_sequence
from mos4d_bench.method import SequenceInfo, make_method
from mos4d_bench.runner import run
from mos4d_bench.scoring.confusion import Confusion
from mos4d_bench.testing import write_toy_sequence


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    root = write_toy_sequence(tmp_path_factory.mktemp("sf"), "00", n_scans=6, n_points=4000, box_speed=10.0)
    return open_sequence(root, "00")


def observe(scan):
    return {"points": scan.points4(), "pose": scan.pose, "timestamp": scan.timestamp, "scan_index": scan.index}


def run_scores(method, seq):
    method.reset(SequenceInfo(seq.name, len(seq), seq.scan_period, True))
    return [method.step(observe(scan)).scores for scan in seq]


def test_shapes_range_and_first_scan(toy):
    scores = run_scores(SceneFlowMethod(), toy)
    for scan, s in zip(toy, scores):
        assert s.shape == (len(scan),) and s.dtype == np.float32
        assert np.all((s >= 0) & (s <= 1))
    assert not scores[0].any()  # no previous scan, no flow


def test_deterministic_and_reset_clears_state(toy):
    method = SceneFlowMethod()
    first, second = run_scores(method, toy), run_scores(method, toy)
    for a, b in zip(first, second):
        np.testing.assert_array_equal(a, b)


def test_finds_the_moving_box_and_refinement_helps(toy):
    def score(method):
        counts = Confusion()
        for scan, s in zip(toy, run_scores(method, toy)):
            if scan.index:
                counts.add(Confusion.of(s > 0.5, scan.labels))
        return counts.iou

    refined, raw = score(SceneFlowMethod(v_th=1.0)), score(SceneFlowMethod(v_th=1.0, refine=False))
    assert refined > 0.5
    assert refined > raw


def test_runs_through_the_harness_with_cli_parameters(toy):
    summary = run("sceneflow:v_th=2.0,icp_iterations=3", toy)
    assert summary["method"]["params"]["v_th"] == 2.0
    assert summary["iou_final"] > 0.3
    assert make_method("sceneflow:refine=false").refine is False


def test_rigid_fit_recovers_per_cluster_transforms():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(300, 3))
    cluster = np.repeat([0, 1, 2], 100)
    rot = Rotation.random(3, random_state=1).as_matrix()
    trans = rng.normal(size=(3, 3))
    dst = np.einsum("nij,nj->ni", rot[cluster], src) + trans[cluster]
    got_rot, got_trans = rigid_fit(src, dst, cluster, 3, np.ones(300))
    np.testing.assert_allclose(got_rot, rot, atol=1e-9)
    np.testing.assert_allclose(got_trans, trans, atol=1e-9)


def test_ground_and_clusters():
    ground = np.c_[np.random.default_rng(0).uniform(0, 10, (200, 2)), np.zeros(200)]
    box_a = np.c_[np.full((20, 1), 2.0), np.full((20, 1), 2.0), np.linspace(0.5, 1.5, 20)]
    box_b = box_a + [6.0, 6.0, 0.0]
    points = np.vstack([ground, box_a, box_b])
    mask = ground_mask(points, cell=2.0, tolerance=0.3)
    assert mask[:200].all() and not mask[200:].any()
    labels, n = bev_clusters(points[200:], cell=0.5)
    assert n == 2 and len(set(labels[:20])) == 1 and labels[0] != labels[-1]


def test_threshold_sweep_matches_the_runner(toy):
    from mos4d_bench.baselines.sceneflow import sweep_v_th

    sweep = sweep_v_th(toy, (1.0, 2.0))
    assert sweep[2.0] == pytest.approx(run("sceneflow:v_th=2.0", toy)["iou_final"])
    near = sweep_v_th(toy, (1.0, 2.0), max_range=12.0)  # the evaluation range counts, as in the runner
    assert near[1.0] == pytest.approx(run("sceneflow:v_th=1.0", toy, max_range=12.0)["iou_final"])
    assert near[1.0] != pytest.approx(sweep[1.0])


def test_the_v_th_sweep_is_on_validation_data_over_the_test_range():
    """v_th is chosen on the validation sequence, never a test one, and scored as the test suites score."""
    from pathlib import Path

    from mos4d_bench.suites import expand_cells, load_suite

    suites = Path(__file__).resolve().parents[2] / "suites"
    sweep = load_suite(suites / "sceneflow-vth-val-v1.toml")
    cells = expand_cells(sweep, "/nonexistent", resolve=False)
    assert {c.method for c in cells} == {"sceneflow"}
    assert SceneFlowMethod().v_th in {c.params["v_th"] for c in cells}  # the default is one of the choices
    for name in ("synthetic-benchmark-v2", "sensor-shift-v2", "synthetic-generalization-v2", "pose-source-v2"):
        test = load_suite(suites / f"{name}.toml")
        assert test.evaluation == sweep.evaluation, name
        sequences = test.dataset.sequences  # a split's name is its sequences
        assert sequences and not set(sequences) & set(sweep.dataset.sequences), name
    assert sweep.dataset.sequences == ["08"] and sweep.dataset.synthetic["domain"] == "urban"
