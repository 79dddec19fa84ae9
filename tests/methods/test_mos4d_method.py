"""The mos4d method: receding window, fusion wiring, strategies, weights, the harness contract."""

import math

import numpy as np
import pytest
import torch

from mos4d_bench.checks import check_method
from mos4d_bench.datasets import open_sequence
from mos4d_bench.method import SequenceInfo
from mos4d_bench.methods.mos4d.fusion import logit
from mos4d_bench.methods.mos4d.method import Mos4dMethod
from mos4d_bench.methods.mos4d.network import MinkUNet14
from mos4d_bench.methods.mos4d.window import ScanBuffer
from mos4d_bench.runner import run
from mos4d_bench.testing import write_toy_sequence

TINY = {"planes": [4] * 8, "init_dim": 4, "voxel_size": 0.5, "n_scans": 3}


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    torch.manual_seed(0)
    model = MinkUNet14(planes=TINY["planes"], init_dim=TINY["init_dim"])
    path = tmp_path_factory.mktemp("w") / "tiny.pt"
    torch.save({"state_dict": model.state_dict(), "config": TINY}, path)
    return path


def _obs(scan):
    return {"points": scan.points4(), "pose": scan.pose, "timestamp": scan.timestamp, "scan_index": scan.index}


def test_window_moves_past_scans_into_current_frame():
    buf = ScanBuffer(n_scans=3, skip=2)
    world_point = np.array([[10.0, 0.0, 0.0]], np.float32)
    for i in range(6):
        pose = np.eye(4)
        pose[0, 3] = i  # sensor drives +1 m per scan
        buf.push(i, world_point - pose[:3, 3].astype(np.float32), pose)
    w = buf.window()
    assert [m.index for m in w.members] == [1, 3, 5]
    np.testing.assert_allclose(w.points[:, :3], np.repeat(world_point - [5, 0, 0], 3, axis=0), atol=1e-5)
    np.testing.assert_array_equal(w.points[:, 3], [-2, -1, 0])
    no_poses = ScanBuffer(n_scans=3, skip=1, use_poses=False)
    for m in w.members:
        no_poses.push(m.index, m.points, m.pose)
    np.testing.assert_allclose(no_poses.window().points[:, 0], [9, 7, 5])


def test_bayes_fusion_of_known_logits(weights, tmp_path):
    """With a stub network, every scan's final score is the Bayes filter over its N predictions."""
    seq = open_sequence(write_toy_sequence(tmp_path, n_scans=6, n_points=200), "00")
    method = Mos4dMethod(n_scans=3, prior=0.25, weights=str(weights))
    method.reset(SequenceInfo("00", len(seq), 0.1, True))
    calls = []

    def stub(points):
        calls.append(points[:, 3].copy())
        return np.full(len(points), logit(0.4), np.float32)  # xi = 0.4 for every point

    method.predict = stub
    outputs = [method.step(_obs(scan)) for scan in seq]
    assert method.horizon == 2
    assert sorted(outputs[4].revisions) == [2, 3]
    np.testing.assert_allclose(outputs[4].scores, 0.4, rtol=1e-5)  # online: the network's own output
    # scan 2 got its third prediction at step 4: l = 3 (logit(0.4) - logit(0.25))
    expected = 1 / (1 + math.exp(-3 * (logit(0.4) - logit(0.25))))
    np.testing.assert_allclose(outputs[4].revisions[2], expected, rtol=1e-5)
    assert 0 not in method.filter.beliefs  # beliefs leave with their scans
    np.testing.assert_array_equal(np.unique(calls[0]), [0])
    np.testing.assert_array_equal(np.unique(calls[4]), [-2, -1, 0])


def test_strategies_change_revisions(weights, tmp_path):
    seq = open_sequence(write_toy_sequence(tmp_path, n_scans=7, n_points=200), "00")
    online = Mos4dMethod(n_scans=3, strategy="online", weights=str(weights))
    assert online.horizon == 0
    window = Mos4dMethod(n_scans=3, strategy="window", weights=str(weights))
    window.reset(SequenceInfo("00", len(seq), 0.1, True))
    revised = [sorted(window.step(_obs(s)).revisions) for s in seq]
    assert revised == [[], [], [0, 1], [], [], [3, 4], []]


def test_runs_through_the_harness(weights, tmp_path):
    seq = open_sequence(write_toy_sequence(tmp_path, n_scans=6, n_points=300), "00")
    summary = run(f"mos4d:n_scans=3,weights={weights}", seq, out=tmp_path / "out")
    assert summary["n_scans"] == 6
    assert 0.0 <= summary["iou_online"] <= 1.0 and 0.0 <= summary["iou_final"] <= 1.0
    assert summary["method"]["params"]["prior"] == 0.25


def test_check_method_accepts_mos4d(weights):
    report = check_method(f"mos4d:n_scans=2,weights={weights}", n_scans=4, n_points=200)
    assert report["ok"] and report["deterministic"] and report["horizon"] == 1


def test_missing_weights_name_the_train_command(tmp_path):
    # Settings come from the weights, so a missing file is found when the method is built.
    with pytest.raises(FileNotFoundError, match="mos4d-bench train mos4d"):
        Mos4dMethod(weights=str(tmp_path / "nope.pt"))


def test_scan_period_mismatch_is_refused(weights):
    method = Mos4dMethod(n_scans=3, dt=0.2, weights=str(weights))
    with pytest.raises(ValueError, match="scan_period"):
        method.reset(SequenceInfo("00", 3, 0.05, True))


def test_logit_cache_gives_identical_results_for_every_prior(weights, tmp_path):
    seq = open_sequence(write_toy_sequence(tmp_path / "d", n_scans=5, n_points=300), "00")
    cache = tmp_path / "cache"
    base = run(f"mos4d:n_scans=3,prior=0.1,weights={weights}", seq)
    first = run(f"mos4d:n_scans=3,prior=0.1,weights={weights},cache={cache}", seq)
    files = sorted(cache.rglob("*.npy"))
    assert len(files) == 5
    stamps = [f.stat().st_mtime_ns for f in files]
    again = run(f"mos4d:n_scans=3,prior=0.1,weights={weights},cache={cache}", seq)
    assert [f.stat().st_mtime_ns for f in sorted(cache.rglob("*.npy"))] == stamps  # read, not recomputed
    for key in ("iou_online", "iou_final", "precision", "recall"):
        assert base[key] == first[key] == again[key]
    other = run(f"mos4d:n_scans=3,prior=0.9,weights={weights},cache={cache}", seq)
    assert len(sorted(cache.rglob("*.npy"))) == 5  # a new prior reuses the network's outputs
    assert other["iou_online"] == base["iou_online"]


def test_a_sequence_slower_than_the_window_dt_is_said(tmp_path):
    """2 Hz keyframes (real nuScenes samples): the window's scans are 0.5 s apart, not the weights' 0.1 s."""
    from mos4d_bench.datasets import open_sequence
    from mos4d_bench.runner import run
    from mos4d_bench.testing import write_toy_sequence

    root = write_toy_sequence(tmp_path, "00", n_scans=3, n_points=200, scan_period=0.5)
    with pytest.warns(UserWarning, match=r"scans are 0.500 s apart, not the dt = 0.1 s of its weights"):
        run("mos4d", open_sequence(root, "00"))
