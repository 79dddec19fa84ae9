"""Imported rows (``predictions:dir=``) in suites and on the leaderboard: marked "imported", latency not measured."""

import pandas as pd
from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.datasets import open_sequence
from mos4d_bench.runner import run
from mos4d_bench.testing import write_toy_sequence

SUITE = """
name = "toy-imported"
version = 1
[dataset]
root = "{root}"
sequences = ["00", "01"]
[report]
title = "Toy with an imported row"
columns = ["rank", "cell", "iou_final", "iou_online", "latency_ms_p50", "hz", "status"]
[[methods]]
name = "static"
[[methods]]
name = "random"
params = {{ p = 0.3, seed = 2 }}
[[methods]]
name = "predictions"
label = "external"
params = {{ dir = "{pred}" }}
"""


def test_suite_and_leaderboard_mark_imported_rows(tmp_path):
    root = tmp_path / "data"
    write_toy_sequence(root, "00", n_scans=3, n_points=200)
    write_toy_sequence(root, "01", n_scans=3, n_points=200, seed=2)
    for name in ("00", "01"):  # an "external system": random's labels, written as official files
        run("random:p=0.3,seed=2", open_sequence(root, name), out=tmp_path / "ext" / name, export_predictions=True)
        (tmp_path / "ext" / name / "predictions").rename(tmp_path / f"pred{name}")
    pred = tmp_path / "pred"
    for name in ("00", "01"):
        (pred / "sequences").mkdir(parents=True, exist_ok=True)
        (tmp_path / f"pred{name}" / "sequences" / name).rename(pred / "sequences" / name)
    suite = tmp_path / "toy-imported.toml"
    suite.write_text(SUITE.format(root=root, pred=pred))
    out, runs = tmp_path / "lb", tmp_path / "runs"
    res = CliRunner().invoke(app, ["leaderboard", "--suites", str(suite), "--out", str(out), "--runs", str(runs)])
    assert res.exit_code == 0, res.output
    table = pd.read_csv(out / "toy-imported.csv").set_index("cell")
    assert table.loc["external", "imported"] and not table.loc["random", "imported"]
    assert table.loc["external", "iou_final"] == table.loc["random", "iou_final"]  # the same labels, the same score
    assert pd.isna(table.loc["external", "latency_ms_p50"]) and table.loc["random", "latency_ms_p50"] > 0
    md = (out / "toy-imported.md").read_text()
    row = next(line for line in md.splitlines() if "external" in line)
    assert "external (imported)" in row and row.count("not measured") == 2, row
    assert "(imported): labels computed outside this harness" in md
    assert "not measured" not in next(line for line in md.splitlines() if "| random " in line)
    own = (runs / "toy-imported" / "leaderboard.md").read_text()  # the suite's own table
    assert "predictions (imported)" in own and "(imported): labels computed outside" in own
    # The folder is the row's input: a rewritten prediction file makes the row stale, and --check says so.
    assert CliRunner().invoke(app, ["leaderboard", "--suites", str(suite), "--out", str(out), "--check"]).exit_code == 0
    label = sorted((pred / "sequences" / "00" / "predictions").glob("*.label"))[0]
    label.write_bytes(bytes(len(label.read_bytes())))  # every point static now
    stale = CliRunner().invoke(app, ["leaderboard", "--suites", str(suite), "--out", str(out), "--check"])
    assert stale.exit_code == 1 and "external" in stale.output, stale.output
    gathered = CliRunner().invoke(app, ["leaderboard", "--suites", str(suite), "--out", str(tmp_path / "lb2"),
                                        "--runs", str(runs), "--gather-only"])
    assert gathered.exit_code == 0, gathered.output
    assert pd.read_csv(tmp_path / "lb2" / "toy-imported.csv").set_index("cell").loc["external", "status"] == "stale"
