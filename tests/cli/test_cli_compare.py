"""compare: two runs or suite cells on the same scans, paired intervals, refusal of different scans."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.results import per_scan, read_json, sequence_lengths
from mos4d_bench.scoring.bootstrap import Bootstrap, interval, resample_weights
from mos4d_bench.suites import parse_suite, run_suite
from mos4d_bench.testing import write_toy_sequence


@pytest.fixture(scope="module")
def suite_out(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("compare")
    root = tmp / "data"
    write_toy_sequence(root, "00", n_scans=9, n_points=300)
    write_toy_sequence(root, "01", n_scans=7, n_points=250, seed=4)
    suite = parse_suite({
        "name": "compare-toy", "version": 1, "dataset": {"root": str(root), "sequences": ["01", "00"]},
        "evaluation": {"max_range": 40.0},
        "methods": [{"name": "random", "params": {"seed": 1}, "grid": {"p": [0.2, 0.6]}}, {"name": "oracle"},
                    {"name": "static"}]})
    run_suite(suite, tmp / "out")
    return tmp


def compare(*args):
    return CliRunner().invoke(app, ["compare", *map(str, args)])


def test_per_scan_reads_a_cell_in_its_sequence_order(suite_out):
    cell = suite_out / "out" / "random_p=0.2"
    table = per_scan(cell)
    assert list(table.columns[:2]) == ["sequence", "scan_index"]
    assert sequence_lengths(table) == [7, 9] and list(dict.fromkeys(table["sequence"])) == ["01", "00"]
    assert table[table["sequence"] == "00"]["scan_index"].tolist() == list(range(9))
    summary = read_json(cell / "summary.json")
    assert [int(table[f"{k}_final"].sum()) for k in ("tp", "fp", "fn")] == [summary["tp"], summary["fp"], summary["fn"]]
    assert int(table["tp_online"].sum()) == summary["online"]["tp"]
    one = per_scan(cell / "seq_00")  # a run folder: one sequence, named by its summary
    assert set(one["sequence"]) == {"00"} and len(one) == 9
    with pytest.raises(ValueError, match="no per_scan.csv"):
        per_scan(suite_out)


def test_compare_prints_paired_intervals_and_writes_json_and_figure(suite_out, tmp_path):
    a, b = suite_out / "out" / "oracle", suite_out / "out" / "random_p=0.6"
    res = compare(a, b, "--out", tmp_path, "--block", "3", "--resamples", "500")
    assert res.exit_code == 0, res.output
    assert "A > B holds" in res.output and "blocks of 3 consecutive scans" in res.output
    result = json.loads((tmp_path / "compare.json").read_text())
    assert result["a"]["iou_final"] == 1.0
    assert result["b"]["iou_final"] == pytest.approx(read_json(b / "summary.json")["iou_final"])
    diff = result["difference"]["iou_final"]
    assert diff["difference"] == pytest.approx(1.0 - result["b"]["iou_final"])
    assert diff["ci"][0] <= diff["difference"] <= diff["ci"][1] and diff["verdict"] == "holds"
    # The same resamples as the bootstrap module's own, for the same block, count and seed.
    table = per_scan(b)
    boot = Bootstrap(block=3, resamples=500)
    weights = resample_weights(sequence_lengths(table), boot.block, boot.resamples, boot.seed)
    tp = table["tp_final"].to_numpy()
    assert result["b"]["iou_final_ci"] == pytest.approx(list(interval(tp, tp + table["fp_final"] + table["fn_final"],
                                                                      weights)[1:]))
    assert (tmp_path / "per_scan_iou.png").read_bytes()[:4] == b"\x89PNG"


def test_a_run_against_itself_is_inconclusive_and_short_sequences_are_noted(suite_out):
    a = suite_out / "out" / "random_p=0.2"
    res = compare(a, a)
    assert res.exit_code == 0, res.output
    result = json.loads((suite_out / "out" / "compare_random_p=0.2_vs_random_p=0.2" / "compare.json").read_text())
    assert result["difference"]["iou_final"]["ci"] == [0.0, 0.0]
    assert result["difference"]["iou_final"]["verdict"] == "inconclusive"
    assert "fewer than two blocks of 20 scans" in res.output.replace("\n", " ")


def test_runs_on_other_scans_are_refused_in_one_line(suite_out, tmp_path):
    root = suite_out / "data"
    for name, extra in (("short", ["--frames", "0:5"]), ("range", ["--max-range", "20"]), ("full", [])):
        res = CliRunner().invoke(app, ["run", "--method", "static", "--data", str(root), "--sequence", "00",
                                       "--out", str(tmp_path / name), "--max-range", "40", *extra])
        assert res.exit_code == 0, res.output
    other = tmp_path / "other"
    write_toy_sequence(other, "00", n_scans=9, n_points=320)
    CliRunner().invoke(app, ["run", "--method", "static", "--data", str(other), "--sequence", "00",
                             "--out", str(tmp_path / "other-data"), "--max-range", "40"])
    for name, why in (("short", "4 scans only in the first (00/5, 00/6, 00/7 and 1 more)"),
                      ("range", "evaluation ranges differ"), ("other-data", "differ in point count")):
        res = compare(tmp_path / "full", tmp_path / name)
        assert res.exit_code == 2, res.output
        assert "were not scored on the same scans" in res.output and why in res.output.replace("\n", " ")
        assert "Traceback" not in res.output
    cell = suite_out / "out" / "static"
    res = compare(cell, tmp_path / "full")  # one sequence against the cell's two
    assert res.exit_code == 2 and "scans only in the first (01/0" in res.output.replace("\n", " ")
    assert np.isfinite(per_scan(tmp_path / "full")["latency_ms"]).all()
