"""A claim is judged on a complete table: a suite with a partial or not-run cell of the claim is read by no
claim while another test suite serving it is complete (the large Table I while it accumulates)."""

import pandas as pd

from mos4d_bench.report.evidence import Evidence, _suite_for, complete
from mos4d_bench.suites.spec import ReportSpec


def board(statuses: dict[str, str]) -> pd.DataFrame:
    return pd.DataFrame({"cell": list(statuses), "status": list(statuses.values()),
                         "role": ["proposed" if c == "mos4d" else "baseline" for c in statuses],
                         "iou_final": [0.5 if s == "ok" else None for s in statuses.values()], "oracle": False})


def test_an_incomplete_suite_gives_way_to_a_complete_one():
    suite = ReportSpec(claims=["state-of-the-art"], split="test")
    large = board({"sceneflow": "ok", "mos4d": "partial 3/48 sequences"})
    small = board({"sceneflow": "ok", "mos4d": "ok"})
    assert not complete(large) and complete(small)
    ev = Evidence({"large": large, "small": small}, {"large": suite, "small": suite})
    assert _suite_for(ev, "state-of-the-art") == ("small", None)
    ev = Evidence({"large": large}, {"large": suite})  # nothing complete: the reason is shown, not hidden
    assert _suite_for(ev, "state-of-the-art") == ("large", None)
