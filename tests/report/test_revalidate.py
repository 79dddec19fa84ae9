"""`leaderboard --revalidate`: a cell whose code alone moved is probed on a few scans instead of re-run;
identical counts make it current, a difference leaves it stale until a full run."""

import json
import os
import sys

import pandas as pd
import pytest
from typer.testing import CliRunner

import mos4d_bench.method as method_mod
import mos4d_bench.suites.cells as cells_mod
from mos4d_bench import fingerprint
from mos4d_bench.cli import app
from mos4d_bench.suites.revalidate import CHOSEN, FIXED
from mos4d_bench.testing import write_toy_sequence

# A method outside the project (as a user's package would register one): its scores depend on the
# scan before, so the probe's chosen block must start one scan early to reproduce them.
METHOD = '''
import numpy as np
from mos4d_bench.method import Method
from mos4d_bench.types import StepOutput


class Toy(Method):
    name = "toy"
    context = 1

    def __init__(self, lift: float = 0.5):
        self.lift = float(lift)

    def reset(self, info):
        self.before = None

    def step(self, observation):
        z = np.asarray(observation["points"])[:, 2]
        ref = 0.0 if self.before is None else self.before
        self.before = float(z.mean())
        return StepOutput((np.abs(z - ref) > THRESHOLD * self.lift).astype(np.float32))
'''

SUITE = """
name = "toy-revalidate"
version = 1
[dataset]
root = "{root}"
sequences = ["00", "01"]
[report]
bootstrap = {{ block = 2, resamples = 200 }}
[[methods]]
name = "toy"
grid = {{ lift = [0.5, 1.0] }}
[[methods]]
name = "static"
"""


@pytest.fixture
def toy(tmp_path, monkeypatch):
    root = tmp_path / "data"
    write_toy_sequence(root, "00", n_scans=16, n_points=300)
    write_toy_sequence(root, "01", n_scans=12, n_points=300, seed=2)
    module = tmp_path / "pkg" / "toy_mos_method.py"
    module.parent.mkdir()
    monkeypatch.syspath_prepend(str(module.parent))
    monkeypatch.setitem(method_mod.METHODS, "toy", "toy_mos_method:Toy")
    suite, out, ran = tmp_path / "toy-revalidate.toml", tmp_path / "lb", []
    suite.write_text(SUITE.format(root=root))
    real = cells_mod.run_cell

    def counted(cell, *args, **kwargs):
        ran.append(cell.id)
        return real(cell, *args, **kwargs)

    monkeypatch.setattr(cells_mod, "run_cell", counted)

    def write_method(threshold: float, helper: str = "") -> None:
        """The method's source; a new mtime, and a fresh import, as after an edit."""
        module.write_text(METHOD.replace("THRESHOLD", str(threshold)) + helper)
        stat = module.stat()
        os.utime(module, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
        sys.modules.pop("toy_mos_method", None)
        fingerprint._origin.cache_clear()  # a module found in another test's folder is not this one
        fingerprint._outside_origin.cache_clear()

    def cli(*args):
        ran.clear()
        res = CliRunner().invoke(app, ["leaderboard", "--suites", str(suite), "--out", str(out), *args])
        return res.exit_code, " ".join(res.output.split()), sorted(ran)

    write_method(0.3)
    code, said, _ = cli("--runs", str(tmp_path / "runs"))
    assert code == 0, said
    yield cli, write_method, out
    sys.modules.pop("toy_mos_method", None)


def test_a_change_that_keeps_the_scores_is_revalidated_without_a_full_run(toy):
    cli, write_method, out = toy
    before = pd.read_csv(out / "toy-revalidate.csv")
    assert cli("--check")[0] == 0
    write_method(0.3, helper="\n\ndef unused_helper():\n    return 1\n")  # code moved, behaviour did not
    code, said, _ = cli("--check")
    assert code == 1
    assert said.count(": revalidate (its code changed") == 2 and "--revalidate --suites toy-revalidate" in said
    assert "static" not in said  # its code did not move
    code, said, ran = cli("--revalidate")
    assert code == 0, said
    assert ran == []  # no cell ran in full
    assert said.count("identical counts") == 2 and "2 cell(s) revalidated, 0 differ" in said
    assert cli("--check")[0] == 0
    after = pd.read_csv(out / "toy-revalidate.csv")
    for col in ("iou_final", "iou_online", "precision", "recall", "commit", "latency_ms_p50"):
        assert after.set_index("cell")[col].equals(before.set_index("cell")[col])
    record = json.loads(after.set_index("cell").loc["toy_lift=0.5", "revalidation"])
    assert record["ok"] and record["of"] == 28
    # Each sequence's first FIXED scans and one chosen block of CHOSEN scans, compared final and online.
    assert record["scans"] == 2 * FIXED + CHOSEN and record["steps"] < record["of"]
    assert "revalidated, not re-run: 2 cell(s)" in (out / "toy-revalidate.md").read_text()


def test_a_change_of_the_scores_fails_the_revalidation_and_stays_red_until_a_full_run(toy):
    cli, write_method, out = toy
    write_method(0.2)  # other scores
    assert ": revalidate (" in cli("--check")[1]
    code, said, ran = cli("--revalidate")
    assert code == 1 and ran == []
    assert "toy-revalidate/toy_lift=0.5: differs, needs a full run (sequence 00 scan " in said
    assert "--only-stale --suites toy-revalidate" in said
    code, said, _ = cli("--check")
    assert code == 1 and said.count(": re-run (its revalidation failed: sequence ") == 2
    table = pd.read_csv(out / "toy-revalidate.csv").set_index("cell")
    assert table.loc["toy_lift=0.5", "status"] == "stale" and table.loc["static", "status"] == "ok"
    assert "revalidation at" in table.loc["toy_lift=0.5", "error"]
    # A second --revalidate does not probe again what already failed under this code.
    assert "differs" not in cli("--revalidate")[1]
    code, said, ran = cli("--only-stale", "--runs", str(out.parent / "runs-b"))
    assert code == 0, said
    assert ran == ["toy_lift=0.5", "toy_lift=1.0"]
    assert cli("--check")[0] == 0


def test_changed_weights_or_parameters_ask_for_a_re_run_not_a_revalidation(toy):
    cli, _, out = toy
    table = pd.read_csv(out / "toy-revalidate.csv")
    table.loc[table["cell"] == "static", "ran_inputs"] = '{"folders": [], "weights": ["0123456789abcdef"]}'
    table.loc[table["cell"] == "static", "ran_fingerprint"] = "0" * 16
    table.loc[table["cell"] == "toy_lift=1.0", "params"] = '{"lift": 1.0, "other": 3}'
    table.loc[table["cell"] == "toy_lift=1.0", "ran_fingerprint"] = "0" * 16
    table.to_csv(out / "toy-revalidate.csv", index=False)
    code, said, _ = cli("--check")
    assert code == 1
    assert "static: re-run (its weights or input folders changed" in said
    assert "toy_lift=1.0: re-run (its parameters changed" in said
    assert "--only-stale --suites toy-revalidate" in said


def test_committed_sequences_of_an_unfinished_cell_are_probed_not_run_again(toy):
    cli, write_method, out = toy
    whole = pd.read_csv(out / "toy-revalidate.csv").set_index("cell")
    runs = out.parent
    code, said, _ = cli("--runs", str(runs / "runs-share"), "--sequences", "00")  # a share: the cells are partial
    assert code == 0, said
    ledger = out / "toy-revalidate.partial"
    assert len(list(ledger.rglob("*.json.gz"))) == 3
    write_method(0.3, helper="\n\ndef unused_helper():\n    return 1\n")  # code moved, behaviour did not
    code, said, ran = cli("--revalidate")
    assert code == 0, said
    assert ran == [] and said.count("sequence 00: revalidated on") == 2  # the toy cells; static's code did not move
    assert "2 committed sequence(s) of unfinished cells revalidated, 0 differ" in said
    # A fresh clone takes 00 back under the new code and runs 01 only; the rows equal one full run's.
    code, said, _ = cli("--only-stale", "--runs", str(runs / "runs-rest"), "--sequences", "01")
    assert code == 0, said
    assert "3 finished sequence(s) of unfinished cells taken from the committed" in said
    table = pd.read_csv(out / "toy-revalidate.csv").set_index("cell")
    assert set(table["status"]) == {"ok"} and not ledger.exists()
    for col in ("iou_final", "iou_online", "n_scans"):
        assert table[col].equals(whole.loc[table.index, col]), col


def test_a_committed_sequence_whose_counts_moved_runs_again(toy):
    cli, write_method, out = toy
    runs = out.parent
    assert cli("--runs", str(runs / "runs-share"), "--sequences", "00")[0] == 0
    write_method(0.2)  # other scores
    code, said, _ = cli("--revalidate")
    assert code == 1
    assert said.count("sequence 00: differs, needs a full run (sequence 00 scan ") == 2
    assert "--only-stale --suites toy-revalidate --cells toy_lift=0.5 --sequences 00" in said
    assert "sequence 00" not in cli("--revalidate")[1]  # not probed again under the same code
    code, said, _ = cli("--only-stale", "--runs", str(runs / "runs-rest"), "--sequences", "00")
    assert code == 0, said
    assert "1 finished sequence(s) of unfinished cells taken from the committed" in said  # static's only


def test_a_census_counted_by_other_code_is_counted_again_by_the_revalidation(toy):
    cli, write_method, out = toy
    census = out / "toy-revalidate.census.csv.gz"
    assert census.is_file() and "fp_static_share" in (out / "toy-revalidate.md").read_text()
    census.unlink()  # as after a change to the counting code: the committed census is not current
    code, said, _ = cli("--check")
    assert code == 1 and "toy-revalidate: recount (no label census" in said
    write_method(0.3, helper="\n\ndef unused_helper():\n    return 1\n")
    code, said, ran = cli("--revalidate")
    assert code == 0 and ran == [], said
    assert census.is_file() and "label census of 28 scans counted from the data" in said
    assert "fp_static_share" in (out / "toy-revalidate.md").read_text()  # the table keeps its false alarms
    assert cli("--check")[0] == 0
