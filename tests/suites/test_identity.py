"""A cell's fingerprint: inputs named by its parameters count, a method's own output cache does not
(but each code fingerprint memoises into its own part of it)."""

import json
from dataclasses import replace
from pathlib import Path

import pytest

import mos4d_bench.method
from mos4d_bench.suites import cells
from mos4d_bench.suites.identity import cell_fingerprint, method_params
from mos4d_bench.suites.spec import Cell, CellData, Evaluation


def test_a_cache_folder_is_a_memo_but_a_prediction_folder_is_an_input(tmp_path):
    cache = tmp_path / "mos4d-logits"
    cache.mkdir()
    params = {"strategy": "bayes", "cache": str(cache)}
    empty = cell_fingerprint("mos4d", "semantickitti", params)
    (cache / "0123abcd").mkdir()
    (cache / "0123abcd" / "000000.npy").write_bytes(b"logits of another cell")
    # Other cells writing to the shared cache, or a clone without it, leave the identity as it was.
    assert cell_fingerprint("mos4d", "semantickitti", params) == empty
    assert cell_fingerprint("mos4d", "semantickitti", {**params, "cache": str(tmp_path / "absent")}) == empty
    assert "folders" not in empty

    pred = tmp_path / "pred"
    pred.mkdir()
    (pred / "000000.label").write_bytes(b"\x00" * 8)
    before = cell_fingerprint("predictions", "semantickitti", {"dir": str(pred)})
    (pred / "000000.label").write_bytes(b"\x01" * 8)  # a rewritten prediction file is new input
    after = cell_fingerprint("predictions", "semantickitti", {"dir": str(pred)})
    assert before["folders"] != after["folders"] and before["sha256"] != after["sha256"]


def test_a_memo_is_kept_apart_per_code_fingerprint(tmp_path, monkeypatch):
    cache = str(tmp_path / "mos4d-logits")
    cell = Cell(id="c", dir=str(tmp_path / "c"), method="mos4d", params={"strategy": "bayes", "cache": cache},
                dataset=CellData(format="semantickitti", sequences=["00"], frames=None, root=str(tmp_path)),
                evaluation=Evaluation(0, None), seed=0, export_predictions=False, suite_name="s", suite_version=1,
                fingerprint={"code": "aaaa"})
    changed = replace(cell, fingerprint={"code": "bbbb"})  # the engine or the network edited since
    old, new = method_params(cell)["cache"], method_params(changed)["cache"]
    # New code never reads what old code memoised; the cell's config (its identity) is unchanged.
    assert old != new and Path(old).parent == Path(new).parent == Path(cache)
    assert method_params(cell)["strategy"] == "bayes" and cell.params["cache"] == cache

    received = []

    def make_method(name, **params):
        received.append(params)
        raise RuntimeError("stop here")

    monkeypatch.setattr(mos4d_bench.method, "make_method", make_method)
    monkeypatch.setattr(cells, "make_method", make_method)
    error = cells.run_cell(cell)  # the path every suite backend runs a cell through
    assert received == [{"strategy": "bayes", "cache": old}]
    assert "stop here" in json.loads(error.read_text())["error"]
    with pytest.raises(RuntimeError, match="stop here"):
        cells.run_sequence(changed, "00")
    assert received[-1]["cache"] == new


# A source with what Python versions parse differently (3.12: type_params on every function and class;
# 3.13: ast.dump leaves out empty fields): its digest was computed on Pythons 3.10-3.13 alike.
PINNED_SOURCE = '''
"""A module."""
from __future__ import annotations

import numpy as np


class Filter:
    """Log-odds fusion."""

    prior: float = 0.5

    def update(self, p: np.ndarray, *, clip: float = 1e-6) -> np.ndarray:
        p = np.clip(p, clip, 1 - clip)
        return np.log(p / (1 - p)) - np.log(self.prior / (1 - self.prior))


async def ticks(n):
    for i in range(n):
        yield f"{i:>4d} {n!r}"
'''
PINNED_DIGEST = "c6c317c10f4def4528402046e2011292ba311501bf42c2211bd4a5bfec2b89a8"


def test_a_code_fingerprint_does_not_depend_on_the_python_running_it(tmp_path):
    from mos4d_bench import fingerprint

    path = tmp_path / "filter.py"
    path.write_text(PINNED_SOURCE)
    assert fingerprint._file_digest(str(path), path.stat().st_mtime_ns) == PINNED_DIGEST
    # docstrings and comments are not code; a changed constant is
    path.write_text(PINNED_SOURCE.replace('"""Log-odds fusion."""', "# fusion").replace("# fusion", ""))
    assert fingerprint._file_digest(str(path), path.stat().st_mtime_ns + 1) == PINNED_DIGEST
    path.write_text(PINNED_SOURCE.replace("0.5", "0.25"))
    assert fingerprint._file_digest(str(path), path.stat().st_mtime_ns + 2) != PINNED_DIGEST
