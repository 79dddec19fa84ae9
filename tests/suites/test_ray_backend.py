"""A tiny suite on a local Ray instance gives exactly the local run's results (skipped without Ray)."""

import json

import pandas as pd
import pytest

from mos4d_bench.suites import parse_suite, run_suite
from mos4d_bench.suites.backends import RayBackend
from mos4d_bench.testing import write_toy_sequence

ray = pytest.importorskip("ray")

# Everything but timing and memory, which differ between any two runs.
SAME = ["cell", "method", "params", "oracle", "iou_final", "iou_online", "precision", "recall", "f1", "n_scans",
        "status"]


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_ray_cells_and_sequences_match_a_local_run(tmp_path, local_ray):
    root = tmp_path / "data"
    write_toy_sequence(root, "00", n_scans=4, n_points=300)
    write_toy_sequence(root, "01", n_scans=3, n_points=250, seed=4)
    suite = parse_suite({
        "name": "ray-toy", "version": 1, "dataset": {"root": str(root), "sequences": ["00", "01"]},
        "evaluation": {"max_range": 40.0}, "run": {"export_predictions": True},
        "methods": [{"name": "static"}, {"name": "random", "params": {"seed": 2}, "grid": {"p": [0.1, 0.6]}},
                    {"name": "oracle"}, {"name": "random", "label": "bad-p", "params": {"p": 3.0}}]})
    local = run_suite(suite, tmp_path / "local")
    remote = run_suite(suite, tmp_path / "ray", backend=RayBackend())
    pd.testing.assert_frame_equal(local[SAME], remote[SAME])
    assert remote.set_index("cell").loc["bad-p", "status"] == "failed"
    assert "p must lie in [0, 1]" in json.loads((tmp_path / "ray" / "bad-p" / "error.json").read_text())["error"]
    for cell in ("random_p=0.6", "oracle"):
        for seq in ("00", "01"):
            a = json.loads((tmp_path / "local" / cell / f"seq_{seq}" / "summary.json").read_text())
            b = json.loads((tmp_path / "ray" / cell / f"seq_{seq}" / "summary.json").read_text())
            assert (a["tp"], a["fp"], a["fn"]) == (b["tp"], b["fp"], b["fn"])
            assert b["predictions"] == str(tmp_path / "ray" / cell / f"seq_{seq}" / "predictions")
        where = f"{cell}/seq_01/predictions/sequences/01/predictions"
        ray_labels = sorted((tmp_path / "ray" / where).iterdir())
        local_labels = sorted((tmp_path / "local" / where).iterdir())
        assert [p.read_bytes() for p in ray_labels] == [p.read_bytes() for p in local_labels]
    # Resume: a second ray run finds every cell finished and submits nothing.
    again = run_suite(suite, tmp_path / "ray", backend=RayBackend())
    pd.testing.assert_frame_equal(remote[SAME], again[SAME])
