"""Claim (iii)'s Fig. 4 line: per window variant, the prior chosen on validation judged on test."""

import json

import numpy as np
import pandas as pd

from mos4d_bench.report.claims import Evidence, claim_receding_bayes
from mos4d_bench.scoring.bootstrap import Bootstrap
from mos4d_bench.suites.intervals import SuiteScans
from mos4d_bench.suites.spec import ReportSpec, Sweep


def board(rows):
    """A suite's table: (cell, role, iou_final, settings the cell ran at)."""
    return pd.DataFrame([{"cell": c, "method": "mos4d", "role": r, "iou_final": iou, "iou_online": iou, "oracle": False,
                          "status": "ok", "settings": json.dumps(s)} for c, r, iou, s in rows])


def counts(tp_per_scan, n=40):
    """Per-scan counts of one cell over two sequences of ``n`` scans: IoU ``tp_per_scan`` / 100 on each."""
    seq = np.repeat(["11", "12"], n)
    return pd.DataFrame({"sequence": seq, "scan_index": np.tile(np.arange(n), 2), "tp_final": tp_per_scan,
                         "union_final": 100, "tp_online": tp_per_scan, "union_online": 100})


def test_the_validated_prior_is_judged_against_the_test_split_best(tmp_path):
    rng = np.random.default_rng(0)
    n2, n5 = {"n_scans": 2, "dt": 0.1}, {"n_scans": 5, "dt": 0.1}
    settings = {"N2_prior=0.25": {**n2, "prior": 0.25}, "N2_prior=0.5": {**n2, "prior": 0.5},
                "N5_prior=0.25": {**n5, "prior": 0.25}, "N5_prior=0.5": {**n5, "prior": 0.5}}
    # Validation chose p0 = 0.5 for N = 2 and p0 = 0.25 for N = 5.
    val_iou = {"N2_prior=0.25": 0.5, "N2_prior=0.5": 0.6, "N5_prior=0.25": 0.7, "N5_prior=0.5": 0.6}
    val = board([(c, "sweep", iou, settings[c]) for c, iou in val_iou.items()])
    # On test, N = 2 keeps its choice; N = 5's best is 0.5, clearly (10 points on every scan).
    test_iou = {"N2_prior=0.25": 40, "N2_prior=0.5": 45, "N5_prior=0.25": 50, "N5_prior=0.5": 60}
    test = board([(c, "sweep", tp / 100, settings[c]) for c, tp in test_iou.items()])
    scans = SuiteScans(["11", "12"], Bootstrap(block=5, resamples=200))
    base = rng.integers(0, 5, 80)
    for cell, tp in test_iou.items():
        scans.add_counts(cell, counts(base + tp))
    ablation = board([("bayes", "proposed", 0.5, {}), ("online", "baseline", 0.4, {})])
    abl_scans = SuiteScans(["11", "12"], Bootstrap(block=5, resamples=200))
    abl_scans.add_counts("bayes", counts(base + 50))
    abl_scans.add_counts("online", counts(base + 40))
    report = {"split": "test", "claims": ["receding-horizon"]}
    suites = {"abl": ReportSpec(**report),
              "sweep": ReportSpec(**report, sweep=Sweep(x="prior"), chosen_on="sweep-val"),
              "sweep-val": ReportSpec(split="val", sweep=Sweep(x="prior"))}
    ev = Evidence({"abl": ablation, "sweep": test, "sweep-val": val}, suites, {"abl": abl_scans, "sweep": scans})

    claim = claim_receding_bayes(ev)
    assert claim["verdict"] == "holds" and claim["source"] == "abl"  # the verdict stays the ablation's
    head = "Fig. 4 on test (sweep), the prior chosen on validation (sweep-val) per window variant: "
    text = claim["numbers"].split(head)[1]
    n2_text, n5_text = text.split("; N5: ")
    assert n2_text.startswith("N2: prior 0.5 chosen, 0.4") and n2_text.endswith("on test, the test's best too")
    assert n5_text.startswith("prior 0.25 chosen, 0.5")
    # The cost of choosing on validation, paired: +0.1000 with an interval excluding zero.
    gain = n5_text.split("best on test prior 0.5: ")[1]
    point, lo = float(gain.split(" ")[0]), float(gain.split("[")[1].split(",")[0])
    assert abs(point - 0.1) < 1e-9 and lo > 0
