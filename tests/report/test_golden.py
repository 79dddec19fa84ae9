"""The golden comparison catches regressions (synthetic inputs; no suite runs here)."""

import copy
import json
import runpy
from pathlib import Path

import pytest

from mos4d_bench.report.golden import compare, diff_table, regressions
from mos4d_bench.suites import expand_cells, load_suite
from mos4d_bench.testing import write_toy_sequence

REPO = Path(__file__).resolve().parents[2]

GOLDEN = {
    "metrics": ["iou_final", "iou_online", "precision", "recall"],
    "counts": ["tp", "fp", "fn", "n_scans"],
    "tolerance": {"default": {"abs": 1e-6, "counts_rel": 0.0}, "sceneflow": {"abs": 1e-4, "counts_rel": 1e-3}},
    "cells": {
        "random_p=0.5": {"method": "random", "iou_final": 0.25, "iou_online": 0.25, "precision": 0.3, "recall": 0.6,
                         "tp": 300, "fp": 700, "fn": 200, "n_scans": 32},
        "sceneflow": {"method": "sceneflow", "iou_final": 0.24, "iou_online": 0.24, "precision": 0.29, "recall": 0.67,
                      "tp": 10000, "fp": 20000, "fn": 5000, "n_scans": 32},
        "static": {"method": "static", "iou_final": 0.0, "iou_online": 0.0, "precision": None, "recall": 0.0,
                   "tp": 0, "fp": 0, "fn": 500, "n_scans": 32},
    },
}


def now_cells():
    return {c: {"status": "ok", **v} for c, v in copy.deepcopy(GOLDEN["cells"]).items()}


def test_identical_values_pass():
    diffs = compare(GOLDEN, now_cells())
    assert len(diffs) == 3 * 8 and not regressions(diffs)


def test_a_metric_beyond_its_tolerance_is_a_regression_and_within_is_not():
    cells = now_cells()
    cells["random_p=0.5"]["iou_final"] += 5e-7  # within abs 1e-6
    cells["sceneflow"]["recall"] += 5e-5  # within sceneflow's abs 1e-4
    assert not regressions(compare(GOLDEN, cells))
    cells["random_p=0.5"]["iou_final"] += 1e-5
    cells["sceneflow"]["recall"] += 1e-3
    bad = regressions(compare(GOLDEN, cells))
    assert {(d.cell, d.key) for d in bad} == {("random_p=0.5", "iou_final"), ("sceneflow", "recall")}
    table = diff_table(bad)
    assert "REGRESSION" in table and "random_p=0.5" in table and "+1.05e-05" in table


def test_counts_are_exact_except_where_a_relative_tolerance_is_stated():
    cells = now_cells()
    cells["sceneflow"]["fp"] += 15  # 0.075 % of 20000: within rel 1e-3
    assert not regressions(compare(GOLDEN, cells))
    cells["random_p=0.5"]["tp"] += 1
    cells["sceneflow"]["fp"] += 100
    found = {(d.cell, d.key) for d in regressions(compare(GOLDEN, cells))}
    assert found == {("random_p=0.5", "tp"), ("sceneflow", "fp")}


def test_other_input_scans_widen_every_bound_to_the_other_data_one_but_no_further():
    golden = copy.deepcopy(GOLDEN)
    golden["tolerance"]["other_data"] = {"abs": 3e-3, "counts_rel": 0.03}
    cells = now_cells()
    cells["random_p=0.5"]["tp"] += 6  # 2 %: a point more or less reshuffles the random draws
    cells["random_p=0.5"]["iou_final"] += 4e-4
    found = {(d.cell, d.key) for d in regressions(compare(golden, cells))}
    assert found == {("random_p=0.5", "tp"), ("random_p=0.5", "iou_final")}
    assert not regressions(compare(golden, cells, same_data=False))
    cells["sceneflow"]["iou_final"] += 0.08  # a changed default is still caught
    found = {(d.cell, d.key) for d in regressions(compare(golden, cells, same_data=False))}
    assert found == {("sceneflow", "iou_final")}
    assert not regressions(compare(GOLDEN, now_cells(), same_data=False))  # no other_data entry: nothing widens


def test_missing_failed_new_and_nan_cells_are_regressions():
    cells = now_cells()
    del cells["static"]
    cells["sceneflow"] = {"status": "failed", "error": "RuntimeError: boom"}
    cells["extra"] = {"status": "ok", "iou_final": 1.0}
    bad = {d.cell: d for d in regressions(compare(GOLDEN, cells))}
    assert set(bad) == {"static", "sceneflow", "extra"}
    assert bad["static"].now == "missing" and "boom" in bad["sceneflow"].now and bad["extra"].now == "new"
    cells = now_cells()
    cells["static"]["precision"] = 0.0  # golden None (no positives) must stay None
    cells["random_p=0.5"]["recall"] = float("nan")
    found = {(d.cell, d.key) for d in regressions(compare(GOLDEN, cells))}
    assert found == {("static", "precision"), ("random_p=0.5", "recall")}


def test_update_needs_a_reason():
    with pytest.raises(SystemExit) as exc:
        runpy.run_path(str(REPO / ".ci" / "smoke.py"), run_name="not_main")["main"](["--update"])
    assert exc.value.code == 2


def test_committed_goldens_cover_every_cell_of_the_ci_suite(tmp_path):
    golden = json.loads((REPO / "tests" / "golden" / "smoke.json").read_text())
    suite = load_suite(REPO / "suites" / "ci-smoke-v1.toml")
    root = write_toy_sequence(tmp_path / "toy", "08", n_scans=2, n_points=50)  # ids only: no tiny world needed
    ids = {c.id for c in expand_cells(suite, tmp_path / "out", data=root)}
    assert set(golden["cells"]) == ids
    assert golden["suite_version"] == suite.version and golden["history"] and golden["history"][0]["reason"]
    assert golden["tolerance"]["default"]["abs"] == 1e-6
