"""The run, suite and demo commands end to end (typer's test runner, toy data)."""

import json

from rerun.chunk import RrdReader
from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.cli import demo as demo_module
from mos4d_bench.testing import write_toy_sequence

runner = CliRunner()


def test_run_command_writes_summary_predictions_and_recording(tmp_path):
    root = write_toy_sequence(tmp_path / "data", n_scans=4, n_points=300)
    out = tmp_path / "out"
    res = runner.invoke(app, ["run", "--method", "random:p=0.2,seed=4", "--data", str(root),
                              "--format", "semantickitti",
                              "--sequence", "00", "--frames", "1:4", "--out", str(out), "--export-predictions",
                              "--rerun", str(tmp_path / "r.rrd"), "--max-range", "30"])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["n_scans"] == 3 and summary["method"]["params"] == {"p": 0.2, "seed": 4}
    assert summary["evaluation"]["max_range"] == 30.0
    assert sorted(p.name for p in (out / "predictions" / "sequences" / "00" / "predictions").iterdir()) == \
        ["000001.label", "000002.label", "000003.label"]
    assert "/world/lidar/points" in {c.entity_path for c in RrdReader(tmp_path / "r.rrd").stream().to_chunks()}
    assert "iou_final" in res.output


def test_run_command_rejects_unknown_method(tmp_path):
    root = write_toy_sequence(tmp_path / "data", n_scans=2, n_points=100)
    res = runner.invoke(app, ["run", "-m", "nope", "-d", str(root), "-o", str(tmp_path / "o")])
    assert res.exit_code == 2 and "unknown method 'nope'" in res.output


def test_suite_command_in_a_process_pool_then_resumes(tmp_path):
    root = write_toy_sequence(tmp_path / "data", n_scans=3, n_points=200)
    args = ["suite", "smoke-v1", "--out", str(tmp_path / "s"), "--data", str(root), "--jobs", "2",
            "--rerun", str(tmp_path / "s.rrd")]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    assert (tmp_path / "s" / "leaderboard.md").read_text().count("| ok |") == 4
    # Piped (as in CI or `> log`), the table keeps whole headers and cells: not cut to 80 columns
    assert all(name in res.output for name in ("iou_final", "iou_online", "precision", "latency_ms_p50"))
    assert "/suite/final_iou" in {c.entity_path for c in RrdReader(tmp_path / "s.rrd").stream().to_chunks()}
    again = runner.invoke(app, args[:-2])
    assert again.exit_code == 0 and "oracle" in again.output


def test_demo_runs_every_available_method_on_a_held_out_sequence(tmp_path, monkeypatch):
    root = write_toy_sequence(tmp_path / "synthetic", "11", n_scans=3, n_points=300)
    write_toy_sequence(root, "00", n_scans=3, n_points=300, seed=7)  # a training sequence: never the demo's
    monkeypatch.setattr(demo_module, "demo_dataset", lambda preset="tiny": root)
    res = runner.invoke(app, ["demo", "--out", str(tmp_path / "demo"), "--methods", "static,random,oracle"],
                        env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    assert "sequence 11 (test split; the shipped weights were trained on 00, 01, 02, 03 and chosen on 08)" \
        in " ".join(res.output.split())
    board = (tmp_path / "demo" / "leaderboard.md").read_text()
    for name in ("static", "random", "oracle (oracle)"):
        assert name in board
    summaries = [json.loads((tmp_path / "demo" / m / "seq_11" / "summary.json").read_text())
                 for m in ("static", "random")]
    assert all(s["dataset"]["sequence"] == "11" for s in summaries)
    assert all(s["memory_measurement"] and s["peak_rss_mb"] > 0 for s in summaries)
    assert (tmp_path / "demo" / "demo.rrd").is_file()


def test_demo_without_the_synthetic_world_says_so(monkeypatch, tmp_path):
    def missing(preset="tiny"):
        raise ImportError("the synthetic world is not available in this install")

    monkeypatch.setattr(demo_module, "demo_dataset", missing)
    res = runner.invoke(app, ["demo", "--out", str(tmp_path / "d")])
    assert res.exit_code == 2 and "not available" in res.output
