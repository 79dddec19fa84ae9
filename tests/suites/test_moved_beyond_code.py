"""What may be revalidated by probe: one rule for committed rows and for committed sequences of
unfinished cells (`moved_beyond_code`), so the two cannot drift apart."""

from types import SimpleNamespace

import pytest

from mos4d_bench.suites.partial import _code_alone_moved
from mos4d_bench.suites.revalidate import moved_beyond_code

NOW = {"sha256": "new", "code": "c2", "weights": [["w.pt", "aa"]], "folders": []}


def cell(**params):
    return SimpleNamespace(fingerprint=dict(NOW), params=params)


def then(**changes):
    return {**NOW, "sha256": "old", "code": "c1", **changes}


@pytest.mark.parametrize("changes, params, last, reason", [
    ({}, {}, None, None),
    ({"weights": [["w.pt", "bb"]]}, {}, None, "its weights or input folders changed"),
    ({"folders": [["data", "ff"]]}, {}, None, "its weights or input folders changed"),
    ({"maps": {"voxel": 0.1}}, {}, None, "its map evaluation (code or [maps] settings) changed"),
    ({}, {"prior": 0.25}, None, "its parameters changed"),
    ({}, {}, {"ok": False, "code": "c2", "first_difference": "scan 3"}, "its revalidation failed: scan 3"),
    ({}, {}, {"ok": False, "code": "c0"}, None),  # failed under older code: today's code may be probed
])
def test_only_a_run_whose_code_alone_moved_may_be_probed(changes, params, last, reason):
    assert moved_beyond_code(then(**changes), params, last, cell()) == reason
    record = {"fingerprint": then(**changes), "params": params, "revalidation": last}
    assert _code_alone_moved(record, cell()) is (reason is None)


def test_a_sequence_of_todays_code_or_of_unknown_code_is_not_probed():
    assert not _code_alone_moved({"fingerprint": dict(NOW), "params": {}}, cell())
    assert not _code_alone_moved({"fingerprint": then(code=None), "params": {}}, cell())
    assert not _code_alone_moved({"params": {}}, cell())
