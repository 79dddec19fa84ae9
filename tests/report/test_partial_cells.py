"""Results that accumulate: a cell run a share of its sequences at a time shows as partial, its finished
sequences are committed beside the table, and a fresh clone picks up where the last sitting stopped."""

import pandas as pd
import pytest
from typer.testing import CliRunner

import mos4d_bench.suites.cells as cells_mod
from mos4d_bench.cli import app
from mos4d_bench.testing import write_toy_sequence

SUITE = """
name = "toy-partial"
version = 1
[dataset]
root = "{root}"
sequences = ["00", "01", "02"]
[report]
bootstrap = {{ block = 2, resamples = 200 }}
[[methods]]
name = "random"
params = {{ p = 0.3 }}
[[methods]]
name = "oracle"
"""


@pytest.fixture
def toy(tmp_path, monkeypatch):
    root = tmp_path / "data"
    for i, name in enumerate(("00", "01", "02")):
        write_toy_sequence(root, name, n_scans=4, n_points=200, seed=i)
    suite = tmp_path / "toy-partial.toml"
    suite.write_text(SUITE.format(root=root))
    ran = []
    real = cells_mod.run

    def counted(method, sequence, **kwargs):
        ran.append(sequence.name)
        return real(method, sequence, **kwargs)

    monkeypatch.setattr(cells_mod, "run", counted)

    def build(out, runs, *flags):
        ran.clear()
        res = CliRunner().invoke(app, ["leaderboard", "--suites", str(suite), "--out", str(tmp_path / out),
                                       "--runs", str(tmp_path / runs), *flags])
        assert res.exit_code == 0, res.output
        table = pd.read_csv(tmp_path / out / "toy-partial.csv").set_index("cell")
        return table, sorted(ran), " ".join(res.output.split())

    return build, tmp_path


def test_a_cell_finished_over_sittings_on_fresh_clones_equals_one_full_run(toy):
    build, tmp = toy
    whole, ran, _ = build("lb-whole", "runs-whole")
    assert len(ran) == 6 and set(whole["status"]) == {"ok"}
    # Sitting 1: only sequence 00 of every cell.
    table, ran, _ = build("lb", "runs-1", "--sequences", "00")
    assert ran == ["00", "00"]
    assert set(table["status"]) == {"partial 1/3 sequences"} and table["iou_final"].isna().all()
    ledger = tmp / "lb" / "toy-partial.partial"
    assert sorted(p.relative_to(ledger).as_posix() for p in ledger.rglob("*.json.gz")) == [
        "oracle/seq_00.json.gz", "random/seq_00.json.gz"]  # one file per sequence: merges cleanly
    code = CliRunner().invoke(app, ["leaderboard", "--check", "--suites", str(tmp / "toy-partial.toml"),
                                    "--out", str(tmp / "lb")])
    assert code.exit_code == 1 and "random: run (partial 1/3 sequences finished" in code.output
    # A build that runs none of a cell's sequences (another cell only, without --only-stale) loses none of them.
    table, ran, _ = build("lb", "runs-x", "--cells", "oracle", "--sequences", "02")
    assert ran == ["02"] and table.loc["random", "status"] == "not run"
    assert (ledger / "random" / "seq_00.json.gz").is_file() and (ledger / "oracle" / "seq_00.json.gz").is_file()
    (ledger / "oracle" / "seq_02.json.gz").unlink()  # as if that sitting had not happened
    # Sitting 2, a fresh clone (no run folders): 00 is taken from the ledger, 01 runs.
    table, ran, said = build("lb", "runs-2", "--only-stale", "--sequences", "01")
    assert ran == ["01", "01"] and "2 finished sequence(s) of unfinished cells taken from the committed" in said
    assert set(table["status"]) == {"partial 2/3 sequences"}
    # Sitting 3, another fresh clone: the rest; the cells finish and leave the ledger.
    table, ran, _ = build("lb", "runs-3", "--only-stale")
    assert ran == ["02", "02"] and set(table["status"]) == {"ok"} and not ledger.exists()
    for col in ("iou_final", "iou_online", "precision", "recall", "n_scans", "iou_final_lo", "iou_final_hi"):
        assert table[col].equals(whole.loc[table.index, col]), col
    scans = pd.read_csv(tmp / "lb" / "toy-partial.scans.csv.gz")
    assert scans.equals(pd.read_csv(tmp / "lb-whole" / "toy-partial.scans.csv.gz"))


def test_a_committed_sequence_made_by_other_code_runs_again(toy):
    build, tmp = toy
    build("lb", "runs-1", "--sequences", "00")
    entry = tmp / "lb" / "toy-partial.partial" / "oracle" / "seq_00.json.gz"
    import gzip
    import json

    record = json.loads(gzip.decompress(entry.read_bytes()))
    record["fingerprint"]["sha256"] = "0" * 16
    entry.write_bytes(gzip.compress(json.dumps(record).encode()))
    table, ran, _ = build("lb", "runs-2", "--only-stale", "--sequences", "00")
    assert ran == ["00"]  # the oracle's 00 again; random's was taken back
    assert set(table["status"]) == {"partial 1/3 sequences"}


def test_an_unknown_sequence_is_one_line(toy):
    _, tmp = toy
    res = CliRunner().invoke(app, ["leaderboard", "--suites", str(tmp / "toy-partial.toml"), "--out", str(tmp / "lb"),
                                   "--runs", str(tmp / "r"), "--sequences", "07"])
    assert res.exit_code == 2 and "--sequences 07: not sequences of suite toy-partial" in res.output


def test_a_share_on_the_process_pool_leaves_cells_partial_not_failed(toy):
    _, tmp = toy
    out = tmp / "pool"
    res = CliRunner().invoke(app, ["suite", str(tmp / "toy-partial.toml"), "--out", str(out), "--jobs", "2",
                                   "--sequences", "00,02"])
    assert res.exit_code == 0, res.output
    board = pd.read_csv(out / "leaderboard.csv").set_index("cell")
    assert set(board["status"]) == {"partial 2/3 sequences"}
    assert not any(out.glob("*/error.json")) and not any(out.glob("*/summary.json"))
    assert sorted(p.parent.name for p in out.glob("*/seq_*/summary.json")) == ["seq_00", "seq_00", "seq_02", "seq_02"]
