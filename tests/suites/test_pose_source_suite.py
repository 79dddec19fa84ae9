"""Pose sources as a suite axis: suites/pose-source-v2.toml's cells, run small on the tiny world."""

from pathlib import Path

import pandas as pd

from mos4d_bench.datasets.synthetic import default_root
from mos4d_bench.report.leaderboard import write_suite_report
from mos4d_bench.suites import expand_cells, load_suite, parse_suite, run_suite

SUITES = Path(__file__).resolve().parents[2] / "suites"


def test_pose_axis_names_cells_and_leaves_other_suites_alone(tmp_path):
    suite = load_suite(SUITES / "pose-source-v2.toml")
    cells = expand_cells(suite, tmp_path)
    sources = ("file", "odometry", "kiss-icp")
    assert [c.id for c in cells] == [f"{m}_poses={p}" for m in ("sceneflow", "mos4d", "mapmos") for p in sources]
    assert [c.dataset.poses for c in cells[:3]] == ["file", "odometry", "kiss-icp"]
    assert suite.dataset.sequences == ["11", "12", "13", "14"] and suite.report.split == "test"
    # A suite without the key keeps its cells' configs (finished cells still resume).
    plain = expand_cells(load_suite(SUITES / "smoke-v1.toml"), tmp_path)
    assert all("poses" not in c.to_dict()["dataset"] for c in plain)


def test_pose_sources_run_with_their_translation_errors(tmp_path, monkeypatch):
    root = default_root("urban", "hdl64", "tiny", progress=False)  # the shared tiny world
    monkeypatch.setenv("MOS4D_BENCH_CACHE", str(tmp_path / "cache"))  # KISS-ICP's poses go here
    table = load_suite(SUITES / "pose-source-v2.toml").to_dict()
    table["dataset"].update(sequences=["11"], frames=[0, 6])
    table["methods"] = [m for m in table["methods"] if m["name"] == "sceneflow"]
    suite = parse_suite(table)
    board = run_suite(suite, tmp_path / "out", data=root).set_index("cell")
    assert (board["status"] == "ok").all(), board.get("error")
    assert board.loc["sceneflow_poses=file", "pose_source"] == "file poses.txt (ground truth)"
    assert pd.isna(board.loc["sceneflow_poses=file", "pose_ate_m"])
    assert board.loc["sceneflow_poses=odometry", "pose_source"] == "odometry (--pose-noise)"
    assert board.loc["sceneflow_poses=kiss-icp", "pose_source"] == "kiss-icp 1.3.0"
    assert 0 < board.loc["sceneflow_poses=odometry", "pose_ate_m"] < 0.05  # drift over 6 scans: millimetres
    # KISS-ICP loses track on the tiny world's sparse scans (512 azimuth steps) of this straight street:
    # it estimates ~0.1 m per scan where the ego drives 0.96 m (ATE 1.4 m); on the default world's
    # full scans its ATE is 0.004-0.05 m (the smoke run). Here: measured, positive, recorded.
    kiss = board.loc["sceneflow_poses=kiss-icp"]
    assert 0 < kiss["pose_ate_m"] < 10 and kiss["pose_rpe_m"] > 0
    written = write_suite_report(suite, board.reset_index(), tmp_path / "lb", tmp_path / "out")
    text = written[1].read_text()
    assert "| pose_source | pose_ate_m | pose_rpe_m |" in text and "- poses: " in text and "kiss-icp 1.3.0" in text
