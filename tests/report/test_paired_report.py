"""``[report] paired``: each cell against the cell differing only in one axis, as a paired difference."""

import numpy as np
import pandas as pd

from mos4d_bench.report.suite_report import paired_lines
from mos4d_bench.scoring.bootstrap import Bootstrap
from mos4d_bench.suites.intervals import SuiteScans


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
    lines = paired_lines(board, scans, {"axis": "poses", "reference": "file"})
    rows = [ln for ln in lines if ln.startswith("| mos4d") or ln.startswith("| scene")]
    # Every scan loses one of ten true positives: exactly -0.1 on every resample.
    assert rows == ["| mos4d_poses=kiss-icp | mos4d_poses=file | -0.1000 [-0.1000, -0.1000] |"]
    assert any("Paired differences to poses = file" in ln for ln in lines)
    assert paired_lines(board, scans, {"axis": "prior", "reference": "0.25"}) == []  # no such axis: nothing
