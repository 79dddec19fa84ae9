"""fp_static_share on suite tables: one label census per suite, reused while current, checked against the counts."""

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.results import per_scan, read_json
from mos4d_bench.suites import parse_suite, run_suite
from mos4d_bench.suites.census import CensusError, census_identity, read_census, suite_census, write_census
from mos4d_bench.suites.intervals import SuiteScans, scan_counts
from mos4d_bench.testing import write_toy_sequence

SUITE = {"name": "fp-toy", "version": 1, "dataset": {"sequences": ["00", "01"]}, "evaluation": {"max_range": 30.0},
         "methods": [{"name": "random", "params": {"seed": 1}, "grid": {"p": [0.1, 0.5]}}, {"name": "oracle"},
                     {"name": "static"}]}


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("census")
    root = tmp / "data"
    write_toy_sequence(root, "00", n_scans=6, n_points=300)
    write_toy_sequence(root, "01", n_scans=5, n_points=250, seed=4)
    suite = parse_suite({**SUITE, "dataset": {**SUITE["dataset"], "root": str(root)}})
    board = run_suite(suite, tmp / "out")
    return tmp, suite, board


def test_the_table_gets_fp_static_share_from_each_cells_fp_over_the_static_points(ran):
    tmp, suite, board = ran
    rows = board.set_index("cell")
    census = read_census(tmp / "out" / "census.csv.gz")[0]
    static = int(census["n_static"].sum())
    for cell in ("random_p=0.1", "random_p=0.5", "oracle", "static"):
        summary = read_json(tmp / "out" / cell / "summary.json")
        assert rows.loc[cell, "fp_static_share"] == pytest.approx(summary["fp"] / static)
        lo, share, hi = (rows.loc[cell, f"fp_static_share{end}"] for end in ("_lo", "", "_hi"))
        assert lo <= share <= hi
        online = sum(read_json(tmp / "out" / cell / f"seq_{s}" / "summary.json")["online"]["fp"] for s in ("00", "01"))
        assert rows.loc[cell, "fp_static_share_online"] == pytest.approx(online / static)
    assert rows.loc["oracle", "fp_static_share"] == 0.0 and rows.loc["static", "fp_static_share"] == 0.0
    assert rows.loc["random_p=0.5", "fp_static_share"] == pytest.approx(0.5, abs=0.05)  # random marks half
    assert "fp_static_share" in (tmp / "out" / "leaderboard.md").read_text()


def test_every_sequence_of_a_cell_writes_its_census_and_share(ran):
    tmp, _, _ = ran
    seq = tmp / "out" / "random_p=0.5" / "seq_00"
    census = pd.read_csv(seq / "census.csv")
    table = per_scan(seq).merge(census, on="scan_index")
    assert (table["tp_final"] + table["fn_final"] == table["n_moving"]).all()
    summary = read_json(seq / "summary.json")
    assert summary["fp_static_share"] == pytest.approx(table["fp_final"].sum() / table["n_static"].sum())


def test_a_current_census_is_reused_and_a_changed_range_is_counted_again(ran, tmp_path, monkeypatch):
    tmp, suite, _ = ran
    path = tmp_path / "fp-toy.census.csv.gz"
    first = suite_census(suite, path)
    assert read_census(path)[1] == census_identity(suite)
    import mos4d_bench.suites.census as census_mod

    monkeypatch.setattr(census_mod, "count_suite", lambda *a, **k: pytest.fail("a current census was counted again"))
    assert suite_census(suite, path).equals(first)
    monkeypatch.undo()
    wider = parse_suite({**SUITE, "dataset": {**suite.dataset.__dict__, "split": None} | {"root": suite.dataset.root},
                         "evaluation": {"max_range": 60.0}})
    assert census_identity(wider)["sha256"] != census_identity(suite)["sha256"]
    assert suite_census(wider, path, count=False) is None  # a gather never counts
    assert suite_census(wider, path)["n_static"].sum() >= first["n_static"].sum()


def test_a_census_that_contradicts_the_counts_is_refused(ran, tmp_path):
    tmp, suite, _ = ran
    census = read_census(tmp / "out" / "census.csv.gz")[0].copy()
    scans = SuiteScans(["00", "01"], suite.report.bootstrap)
    scans.add("oracle", tmp / "out" / "oracle")
    wrong = census.assign(n_moving=census["n_moving"] + 1)
    with pytest.raises(CensusError, match="cell oracle: .* do not fit the label census"):
        scans.set_census(wrong)
    assert not scans.set_census(census.iloc[:-1])  # a scan missing: no share rather than a wrong one
    assert scans.set_census(census)
    fp, static = scans.fp_arrays("oracle")
    assert (fp == 0).all() and (static == census["n_static"].to_numpy()).all()
    assert scan_counts(tmp / "out" / "oracle", ["00", "01"]) is not None


def test_leaderboard_commits_the_census_and_check_names_a_stale_one(tmp_path):
    root = write_toy_sequence(tmp_path / "data", n_scans=4, n_points=200)
    suites = tmp_path / "suites"
    suites.mkdir()
    (suites / "mine-v1.toml").write_text(f'name = "mine"\nversion = 1\n[dataset]\nroot = "{root}"\nsequences = ["00"]\n'
                                         '[report]\nleaderboard = true\n[[methods]]\nname = "random"\n')
    common = ["--suites-dir", str(suites), "--out", str(tmp_path / "lb")]
    res = CliRunner().invoke(app, ["leaderboard", *common, "--runs", str(tmp_path / "runs")])
    assert res.exit_code == 0, res.output
    committed = tmp_path / "lb" / "mine-v1.census.csv.gz"
    table, identity = read_census(committed)
    assert len(table) == 4 and identity["sha256"]
    md = (tmp_path / "lb" / "mine-v1.md").read_text()
    header = next(line for line in md.splitlines() if line.startswith("| rank"))
    assert "| iou_online | fp_static_share | fp_static_share_online |" in header
    assert CliRunner().invoke(app, ["leaderboard", "--check", *common]).exit_code == 0
    write_census(table, {**identity, "sha256": "0" * 16}, committed)
    res = CliRunner().invoke(app, ["leaderboard", "--check", *common])
    assert res.exit_code != 0 and "mine-v1: recount (mine-v1.census.csv.gz was counted with other code" in res.output
    # Rebuilding from the runs counts it again; nothing else runs.
    res = CliRunner().invoke(app, ["leaderboard", *common, "--runs", str(tmp_path / "runs")])
    assert res.exit_code == 0, res.output
    assert read_census(committed)[1]["sha256"] == identity["sha256"]
    assert np.isfinite(pd.read_csv(tmp_path / "lb" / "mine-v1.csv")["fp_static_share"]).all()


def test_by_range_splits_each_cells_counts_and_static_points_over_the_range_bins(tmp_path):
    root = tmp_path / "data"
    write_toy_sequence(root, "00", n_scans=4, n_points=400)
    suite = parse_suite({**SUITE, "dataset": {"root": str(root), "sequences": ["00"]}, "evaluation": {},
                         "report": {"by_range": True}})
    board = run_suite(suite, tmp_path / "out")
    table = pd.read_csv(tmp_path / "out" / "by_range.csv")
    census = read_census(tmp_path / "out" / "census.csv.gz")[0]
    for cell, rows in table.groupby("cell"):
        summary = read_json(tmp_path / "out" / cell / "summary.json")
        assert rows["n_moving"].sum() == summary["tp"] + summary["fn"]
        fp = (rows["fp_static_share"] * rows["n_static"]).sum()
        assert fp == pytest.approx(summary["fp"])
        assert rows["n_static"].sum() == census["n_static"].sum()
    share = board.set_index("cell").loc["random_p=0.5", "fp_static_share"]
    assert 0.3 < share < 0.7
    md = (tmp_path / "out" / "by_range.md").read_text()
    assert "0-10: IoU / P / R / fp_static_share" in md and "| oracle | " in md
