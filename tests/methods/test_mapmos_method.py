"""``mapmos`` step by step with a stand-in network (the belief, the delay's revisions, the map it feeds), its
variants, and ``check_method`` on the real network."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from mos4d_bench.checks import check_method
from mos4d_bench.datasets import open_sequence
from mos4d_bench.method import SequenceInfo, make_method
from mos4d_bench.methods.mapmos import method as mapmos
from mos4d_bench.methods.mapmos.network import build_network
from mos4d_bench.methods.mapmos.settings import weights_bundle
from mos4d_bench.runner import run
from mos4d_bench.testing import write_toy_sequence

pytestmark = pytest.mark.usefixtures("one_thread")

A, B, C = (0.5, 0.5, 0.5), (5.5, 0.5, 0.5), (60.0, 0.0, 0.0)  # near (not mapped), mapped, beyond the 50 m range


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("mapmos") / "small.pt"
    torch.save(weights_bundle(build_network((4, 4, 8, 8, 8, 8, 4, 4), 4), {"voxel_size": 0.1}), path)
    return path


@pytest.fixture
def stub(monkeypatch):
    """The network replaced: scan points nearer than 3 m get +2, the others -1, every map point +4."""
    calls = []

    def predict(network, scan, map_points, scan_index, map_indices, voxel_size):
        calls.append({"scan": scan.numpy().copy(), "map": map_points.numpy().copy(), "index": scan_index,
                      "map_indices": map_indices.numpy().copy()})
        return torch.where(scan[:, 0] < 3, 2.0, -1.0), torch.full((len(map_points),), 4.0)

    monkeypatch.setattr(mapmos, "predict", predict)
    return calls


def replay(method, n=5):
    method.reset(SequenceInfo("toy", n, 0.1, True))
    outputs = [method.step({"points": np.array([A, B, C], np.float32), "pose": np.eye(4), "timestamp": 0.1 * i,
                            "scan_index": 100 + i}) for i in range(n)]
    return outputs, method.flush()


def belief_of_b(t):
    """B's voxel after step t: -1 from the scan at step 0; then the mean of the scan's -1 and t map copies' +4."""
    return -1.0 + sum((4.0 * k - 1.0) / (k + 1.0) for k in range(1, t + 1))


def expected(t_belief):
    return mapmos.scores_of(np.array([2.0 * (t_belief + 1), belief_of_b(t_belief), -np.inf]))[:2].tolist() + [0.0]


def test_mean_logits_accumulate_and_the_delay_revises_earlier_scans(weights, stub):
    method = mapmos.MapMOSMethod(weights=str(weights), delay=3, belief_voxel_size=1.0)
    assert method.horizon == 2 and method.needs_poses and method.context is None
    outputs, late = replay(method)
    for t, out in enumerate(outputs):
        assert np.allclose(out.scores, expected(t)), t  # online: the belief right after the scan's update
        assert list(out.revisions) == ([100 + t - 2] if t >= 2 else [])
        if t >= 2:  # the scan two steps back takes the belief now: 3 scans from it on
            assert np.allclose(out.revisions[100 + t - 2], expected(t))
    assert sorted(late) == [103, 104] and all(np.allclose(late[k], expected(4)) for k in late)
    assert belief_of_b(1) == 0.5 and outputs[0].scores[1] < 0.5 < outputs[1].scores[1]  # B turns moving at step 1
    # what the network saw: the scan within 50 m; the map of earlier scans (A is within 3 m, C beyond 50 m)
    for t, call in enumerate(stub):
        assert np.allclose(call["scan"], [A, B]) and call["index"] == t
        assert len(call["map"]) == t and np.allclose(call["map"], B) and call["map_indices"].tolist() == list(range(t))


def test_variants(weights, stub):
    online_only, _ = replay(mapmos.MapMOSMethod(weights=str(weights), belief=False))
    assert all(np.allclose(o.scores, mapmos.scores_of(np.array([2.0, -1.0, -np.inf]))) and not o.revisions
               for o in online_only)
    no_delay = mapmos.MapMOSMethod(weights=str(weights), delay=1, belief_voxel_size=1.0)
    assert no_delay.horizon == 0
    outputs, late = replay(no_delay)
    assert not late and all(not o.revisions and np.allclose(o.scores, expected(t)) for t, o in enumerate(outputs))
    stub.clear()
    scan_only = mapmos.MapMOSMethod(weights=str(weights), map=False, belief_voxel_size=1.0)
    outputs, _ = replay(scan_only)
    assert all(len(call["map"]) == 0 for call in stub) and len(scan_only.local_map) == 0
    assert all(o.scores[1] < 0.5 for o in outputs)  # B: -1 per scan, no map points to outvote it
    both_off = mapmos.MapMOSMethod(weights=str(weights), map=False, belief=False)
    assert not both_off.needs_poses and both_off.horizon == 0


def test_settings_sources_and_bad_values(weights):
    method = make_method(f"mapmos:weights={weights},delay=4,max_range=-1")
    params, sources = method.params(), method.param_sources()
    assert params["delay"] == 4 and sources["delay"] == "user" and sources["voxel_size"] == "weights"
    assert params["belief_voxel_size"] == 0.25 and sources["belief_voxel_size"] == "default"
    assert params["weights_format"] == "mos4d-bench" and method.horizon == 3
    with pytest.raises(ValueError, match="delay must be >= 1"):
        make_method(f"mapmos:weights={weights},delay=0")
    with pytest.raises(ValueError, match="voxel_size=0.2 contradicts"):
        make_method(f"mapmos:weights={weights},voxel_size=0.2")
    assert make_method(f"mapmos:weights={weights},voxel_size=0.2,strict=false").voxel_size == 0.2
    ok, reason = mapmos.MapMOSMethod.available()
    assert ok or "weights=FILE" in reason


def test_latency_parts_are_recorded(weights):
    method = mapmos.MapMOSMethod(weights=str(weights))
    replay(method, n=3)
    parts = method.latency_parts()
    assert set(parts) == {"map_ms", "network_ms", "belief_ms"} and all(v >= 0 for v in parts.values())
    assert method.timing["scan_points_in"] == 2 and method.timing["map_points_in"] == 2


def test_the_runner_writes_the_latency_parts(weights, tmp_path):
    write_toy_sequence(tmp_path, "00", n_scans=4, n_points=300, seed=0)
    seq = open_sequence(tmp_path, "00")
    summary = run(f"mapmos:weights={weights}", seq, out=tmp_path / "out")
    parts = json.loads((tmp_path / "out" / "summary.json").read_text())["latency_parts_ms"]
    assert parts == summary["latency_parts_ms"] and set(parts) == {"map_ms", "network_ms", "belief_ms"}
    assert 0 < sum(parts.values()) <= summary["latency_ms_mean"]  # timed inside the step
    assert run("static", seq)["latency_parts_ms"] is None  # a method that keeps no split


@pytest.mark.parametrize("variant", ["", ",map=false,belief=false", ",delay=1"])
def test_check_method(weights, variant):
    report = check_method(f"mapmos:weights={weights}{variant}", n_scans=5, n_points=300)
    assert report["ok"] and report["deterministic"]
    assert report["horizon"] == (9 if not variant else 0)
