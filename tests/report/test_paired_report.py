"""``[report] paired``: each cell against the cell differing only in one axis, as a paired difference; a table
whose rows did not change keeps its file."""

from pathlib import Path

import numpy as np
import pandas as pd

from mos4d_bench.report import suite_report
from mos4d_bench.report.suite_report import paired_lines, write_suite_report
from mos4d_bench.scoring.bootstrap import Bootstrap
from mos4d_bench.suites import load_suite
from mos4d_bench.suites.intervals import SuiteScans
from mos4d_bench.suites.spec import Paired

SUITES = Path(__file__).resolve().parents[2] / "suites"


def counts(tp, union):
    n = len(tp)
    return pd.DataFrame({"sequence": ["11"] * n, "scan_index": np.arange(n), "tp_final": tp, "union_final": union,
                         "tp_online": tp, "union_online": union})


def test_paired_lines_pair_cells_by_axis_and_give_the_exact_difference():
    scans = SuiteScans(["11"], Bootstrap(block=2, resamples=200))
    n = 10
    scans.add_counts("mos4d_poses=file", counts(np.full(n, 5), np.full(n, 10)))
    scans.add_counts("mos4d_poses=kiss-icp", counts(np.full(n, 4), np.full(n, 10)))
    scans.add_counts("sceneflow_poses=file", counts(np.full(n, 3), np.full(n, 10)))
    board = pd.DataFrame({"cell": ["mos4d_poses=file", "mos4d_poses=kiss-icp", "sceneflow_poses=file",
                                   "sceneflow_poses=odometry"], "status": ["ok", "ok", "ok", "failed"]})
    lines = paired_lines(board, scans, Paired(axis="poses", reference="file"))
    rows = [ln for ln in lines if ln.startswith("| mos4d") or ln.startswith("| scene")]
    # Every scan loses one of ten true positives: exactly -0.1 on every resample.
    assert rows == ["| mos4d_poses=kiss-icp | mos4d_poses=file | -0.1000 [-0.1000, -0.1000] |"]
    assert any("Paired differences to poses = file" in ln for ln in lines)
    assert paired_lines(board, scans, Paired(axis="prior", reference="0.25")) == []  # no such axis: nothing


def test_a_table_whose_rows_did_not_change_keeps_its_file(tmp_path, monkeypatch):
    suite = load_suite(SUITES / "smoke-v1.toml")
    board = pd.DataFrame({"cell": ["static", "random"], "method": ["static", "random"], "iou_final": [0.0, 0.1],
                          "iou_online": [0.0, 0.1], "status": ["ok", "ok"], "commit": ["abc", "abc"],
                          "oracle": [False, False]})
    md = write_suite_report(suite, board, tmp_path / "lb", tmp_path / "run")[1]
    first = md.read_text()
    real = suite_report.provenance_lines

    def later_build(*args, **kwargs):  # another commit and date, the same table
        return [line.replace("- date: ", "- date: 2099-01-01 was ").replace("- code: git ", "- code: git 0000")
                for line in real(*args, **kwargs)]

    monkeypatch.setattr(suite_report, "provenance_lines", later_build)
    write_suite_report(suite, board, tmp_path / "lb", tmp_path / "run")
    assert md.read_text() == first
    board.loc[1, "iou_final"] = 0.2  # a row changed: the file is rewritten, with the new build lines
    write_suite_report(suite, board, tmp_path / "lb", tmp_path / "run")
    text = md.read_text()
    assert "| random | 0.2000 |" in text and "2099-01-01 was" in text and "- code: git 0000" in text
