"""Claim (v): MapMOS (role ``successor``) against 4DMOS (``proposed``), paired on the same test scans."""

import numpy as np
import pandas as pd

from mos4d_bench.report.claims import Evidence, check_claims, claim_successor
from mos4d_bench.scoring.bootstrap import Bootstrap
from mos4d_bench.suites.intervals import SuiteScans
from mos4d_bench.suites.spec import ReportSpec


def board(rows):
    return pd.DataFrame([{"cell": c, "method": c, "role": r, "iou_final": iou, "iou_online": iou, "oracle": False,
                          "status": "ok"} for c, r, iou in rows])


def counts(tp, n=40):
    return pd.DataFrame({"sequence": np.repeat(["11", "12"], n), "scan_index": np.tile(np.arange(n), 2),
                         "tp_final": tp, "union_final": 100, "tp_online": tp, "union_online": 100})


def evidence(mapmos_tp, mos4d_tp, claims=("state-of-the-art", "successor")):
    rows = board([("mapmos", "successor", mapmos_tp.mean() / 100), ("mos4d", "proposed", mos4d_tp.mean() / 100),
                  ("sceneflow", "baseline", 0.2)])
    scans = SuiteScans(["11", "12"], Bootstrap(block=5, resamples=200))
    for cell, tp in (("mapmos", mapmos_tp), ("mos4d", mos4d_tp), ("sceneflow", np.full(80, 20))):
        scans.add_counts(cell, counts(tp))
    return Evidence({"t1": rows}, {"t1": ReportSpec(claims=list(claims), split="test")}, {"t1": scans})


def test_the_successor_is_judged_against_the_proposed_method_only():
    base = np.random.default_rng(0).integers(0, 5, 80)
    better = claim_successor(evidence(base + 60, base + 50))
    assert better["verdict"] == "holds" and better["source"] == "t1"
    assert "mapmos 0.6" in better["numbers"] and "vs mos4d +0.1000" in better["numbers"]
    assert "sceneflow" not in better["numbers"]  # a baseline is not the successor's rival
    worse = claim_successor(evidence(base + 45, base + 50))
    assert worse["verdict"] == "does not hold" and "vs mos4d -0.0500" in worse["numbers"]
    # Claim (i) does not count the successor among the baselines 4DMOS must beat.
    first = check_claims(evidence(base + 60, base + 50))[0]
    assert first["verdict"] == "holds" and "mapmos" not in first["numbers"]


def test_without_a_suite_or_a_successor_row_the_claim_is_not_run():
    base = np.zeros(80, dtype=int)
    assert claim_successor(evidence(base + 60, base + 50, claims=("state-of-the-art",)))["verdict"] == "not run"
    ev = evidence(base + 60, base + 50)
    ev.boards["t1"] = ev.boards["t1"][ev.boards["t1"]["role"] != "successor"]
    missing = claim_successor(ev)
    assert missing["verdict"] == "not run" and "no cell with role 'successor'" in missing["numbers"]
