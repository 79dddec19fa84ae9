"""`leaderboard --only-stale`: current committed cells are taken back, only stale or new ones run."""

import gzip
import json

import pandas as pd
import pytest
from typer.testing import CliRunner

import mos4d_bench.suites.cells as cells_mod
from mos4d_bench.cli import app
from mos4d_bench.testing import write_toy_sequence

SUITE = """
name = "toy-stale"
version = 1
[dataset]
root = "{root}"
sequences = ["00", "01"]
[report]
bootstrap = {{ block = 2, resamples = 200 }}
[[methods]]
name = "random"
grid = {{ p = [0.1, 0.5], seed = [0, 1] }}
{extra}
"""


@pytest.fixture
def toy(tmp_path, monkeypatch):
    root = tmp_path / "data"
    write_toy_sequence(root, "00", n_scans=4, n_points=200)
    write_toy_sequence(root, "01", n_scans=3, n_points=200, seed=2)
    suite, out, ran = tmp_path / "toy-stale.toml", tmp_path / "lb", []
    real = cells_mod.run_cell

    def counted(cell, *args, **kwargs):
        ran.append(cell.id)
        return real(cell, *args, **kwargs)

    monkeypatch.setattr(cells_mod, "run_cell", counted)

    def build(runs, *flags, extra=""):
        suite.write_text(SUITE.format(root=root, extra=extra))
        ran.clear()
        res = CliRunner().invoke(app, ["leaderboard", "--suites", str(suite), "--out", str(out),
                                       "--runs", str(tmp_path / runs), *flags])
        assert res.exit_code == 0, res.output
        return " ".join(res.output.split()), sorted(ran)

    return build, out


def committed(out):
    return ((out / "toy-stale.csv").read_bytes(), gzip.decompress((out / "toy-stale.scans.csv.gz").read_bytes()),
            (out / "claims.md").read_bytes())


def test_current_cells_are_taken_from_the_committed_table_and_only_the_others_run(toy):
    build, out = toy
    _, ran = build("runs-a")
    assert len(ran) == 4
    before = committed(out)
    # A machine without the run folders: nothing runs, and the tables are written byte for byte again.
    said, ran = build("runs-b", "--only-stale")
    assert ran == [] and "4 cell(s) taken from the committed" in said
    assert committed(out) == before
    # A new cell runs; the current ones are still taken back (a fresh run folder again).
    said, ran = build("runs-c", "--only-stale", extra='[[methods]]\nname = "oracle"')
    assert ran == ["oracle"]
    table = pd.read_csv(out / "toy-stale.csv")
    assert len(table) == 5 and set(table["status"]) == {"ok"} and table["iou_final_lo"].notna().all()
    # A committed row whose code changed since it ran (its fingerprint differs) is stale: it runs again.
    table.loc[table["cell"] == "random_p=0.1_seed=0", "ran_fingerprint"] = "0" * 16
    table.to_csv(out / "toy-stale.csv", index=False)
    _, ran = build("runs-d", "--only-stale", extra='[[methods]]\nname = "oracle"')
    assert ran == ["random_p=0.1_seed=0"]
    rerun = out.parent / "runs-d" / "toy-stale" / "random_p=0.1_seed=0"
    assert (rerun / "seq_00" / "per_scan.csv").is_file() and not (rerun / "counts.csv.gz").exists()
    # Without the flag every cell runs: that is what reproducing a table from a clone means.
    _, ran = build("runs-e", extra='[[methods]]\nname = "oracle"')
    assert len(ran) == 5


def test_a_committed_row_with_other_parameters_or_scans_is_not_taken(toy):
    build, out = toy
    build("runs-a")
    table = pd.read_csv(out / "toy-stale.csv")
    table.loc[table["cell"] == "random_p=0.5_seed=1", "params"] = '{"p": 0.4, "seed": 1}'
    table.to_csv(out / "toy-stale.csv", index=False)
    scans = pd.read_csv(out / "toy-stale.scans.csv.gz", dtype={"sequence": str})
    scans = scans[~((scans["cell"] == "random_p=0.1_seed=1") & (scans["scan_index"] == 0))]
    scans.to_csv(out / "toy-stale.scans.csv.gz", index=False)
    _, ran = build("runs-b", "--only-stale")
    assert ran == ["random_p=0.1_seed=1", "random_p=0.5_seed=1"]


def aged(folder):
    """Make ``folder``'s result look like one of older code: another fingerprint in its summary."""
    summary = json.loads((folder / "summary.json").read_text())
    summary["cell"]["fingerprint"]["sha256"] = "0" * 16
    (folder / "summary.json").write_text(json.dumps(summary))


def test_a_restored_copy_is_refreshed_when_the_committed_row_is_current_again(toy):
    """A run folder restored before a revalidation holds the old fingerprint; the committed row vouches for
    the current code, so the copy is written again rather than shown stale (and a run folder is kept)."""
    build, out = toy
    build("runs-a")
    build("runs-b", "--only-stale")
    copy = out.parent / "runs-b" / "toy-stale" / "random_p=0.1_seed=0"
    aged(copy)  # as restored under older code
    said, ran = build("runs-b", "--only-stale", "--cells", "oracle", extra='[[methods]]\nname = "oracle"')
    assert ran == ["oracle"]
    table = pd.read_csv(out / "toy-stale.csv")
    assert set(table["status"]) == {"ok"} and len(table) == 5
    assert json.loads((copy / "summary.json").read_text())["cell"]["fingerprint"]["sha256"] != "0" * 16
    # A run folder of older code that the committed row vouches for is moved aside, not lost, and restored.
    ran_dir = out.parent / "runs-a" / "toy-stale" / "random_p=0.5_seed=0"
    aged(ran_dir)
    _, ran = build("runs-a", "--only-stale", "--cells", "oracle", extra='[[methods]]\nname = "oracle"')
    table = pd.read_csv(out / "toy-stale.csv")
    assert ran == [] and set(table["status"]) == {"ok"}
    kept = out.parent / "runs-a" / "toy-stale" / "superseded" / "random_p=0.5_seed=0"
    assert (kept / "seq_00" / "per_scan.csv").is_file() and (ran_dir / "counts.csv.gz").is_file()
    # Where the committed row does not vouch for the current code either, the stale run stands, shown stale.
    aged(ran_dir.with_name("random_p=0.1_seed=1"))
    table.loc[table["cell"] == "random_p=0.1_seed=1", "ran_fingerprint"] = "0" * 16
    table.to_csv(out / "toy-stale.csv", index=False)
    build("runs-a", "--only-stale", "--cells", "oracle", extra='[[methods]]\nname = "oracle"')
    table = pd.read_csv(out / "toy-stale.csv")
    assert table.loc[table["cell"] == "random_p=0.1_seed=1", "status"].item() == "stale"
