"""Map-scored suites (``[maps]``): every cell's sequences also scored as cleaned maps of N scans, SA/DA/AA/HA
with intervals from the committed per-unit counts, resumable and fingerprinted like every other suite."""

import gzip
import json
import math
import shutil

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

import mos4d_bench.fingerprint as fingerprint_mod
from mos4d_bench.cli import app
from mos4d_bench.maps.units import UNITS, VIEWS
from mos4d_bench.report.check import check
from mos4d_bench.suites import expand_cells, load_suite
from mos4d_bench.suites.intervals import scan_counts
from mos4d_bench.suites.schema import SuiteError, parse_suite
from mos4d_bench.testing import write_toy_sequence

SUITE = """
name = "toy-maps"
version = 1
[dataset]
root = "{root}"
sequences = ["00", "01"]
{maps}
[report]
rank_by = "{rank}"
columns = ["rank", "cell", "SA", "DA", "AA", "HA", "n_static_kept", "n_dynamic_kept", "iou_final", "status"]
bootstrap = {{ block = 2, resamples = 200 }}
map_view = {{ cell = "random", sequence = "00", unit = 1 }}
[[methods]]
name = "oracle"
[[methods]]
name = "static"
[[methods]]
name = "random"
params = {{ p = 0.2, seed = 0 }}
"""
MAPS = "[maps]\nblock = 4\nmatch = {match}"


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("maps")
    root = tmp / "data"
    write_toy_sequence(root, "00", n_scans=12, n_points=600)
    write_toy_sequence(root, "01", n_scans=10, n_points=600, seed=2)

    def suite(name="toy-maps.toml", maps=True, match=0.05, rank="AA"):
        path = tmp / name
        path.write_text(SUITE.format(root=root, maps=MAPS.format(match=match) if maps else "", rank=rank))
        return path

    def build(out, runs, *flags, path=None):
        res = CliRunner().invoke(app, ["leaderboard", "--suites", str(path or suite()), "--out", str(tmp / out),
                                       "--runs", str(tmp / runs), *flags])
        assert res.exit_code == 0, res.output
        return " ".join(res.output.split())

    build("lb", "runs")
    return tmp, suite, build


def test_oracle_keeps_the_static_map_and_static_removes_nothing(toy):
    tmp, _, _ = toy
    table = pd.read_csv(tmp / "lb" / "toy-maps.csv").set_index("cell")
    assert set(table["status"]) == {"ok"} and list(table.index) == ["oracle", "random", "static"]  # ranked by AA
    assert table.loc["oracle", "SA"] >= 99 and table.loc["oracle", "DA"] >= 99
    assert table.loc["static", "SA"] == 100 and table.loc["static", "DA"] == 0 and table.loc["static", "AA"] == 0
    for _, row in table.iterrows():
        assert row["AA"] == pytest.approx(math.sqrt(row["SA"] * row["DA"]))
        assert row["HA"] == pytest.approx(2 * row["SA"] * row["DA"] / (row["SA"] + row["DA"]) if row["DA"] else 0)
        assert row["n_static_kept"] + row["n_static_removed"] == row["n_gt_static"]
        assert row["n_dynamic_removed"] + row["n_dynamic_kept"] == row["n_gt_dynamic"] > 0
        for score in ("SA", "DA", "AA", "HA"):
            assert row[f"{score}_lo"] - 1e-9 <= row[score] <= row[f"{score}_hi"] + 1e-9
    assert 70 < table.loc["random", "SA"] < 90 and table.loc["random", "DA"] < 40  # a fifth of every map dropped
    md = (tmp / "lb" / "toy-maps.md").read_text()
    oracle = next(line for line in md.splitlines() if line.startswith("| 1 | oracle"))
    assert "| 100.00 [100.00, 100.00] |" in oracle  # the shown scores carry their intervals
    assert "map intervals: 95% bootstrap over maps: the 6 units" in md
    assert (tmp / "lb" / "toy-maps.png").is_file() and (tmp / "lb" / "toy-maps-map.png").is_file()
    assert "![toy-maps](toy-maps-map.png)" in md


def test_the_committed_units_reproduce_the_table_and_restore_it(toy):
    tmp, _, build = toy
    table = pd.read_csv(tmp / "lb" / "toy-maps.csv").set_index("cell")
    units = pd.read_csv(tmp / "lb" / "toy-maps.maps.csv.gz", dtype={"sequence": str})
    for cell, frame in units.groupby("cell"):
        # 00: scans 0-3, 4-7, 8-11; 01: 0-3, 4-7, 8-9 -- each a map of its own
        assert frame[["sequence", "first_scan", "last_scan"]].values.tolist() == [
            ["00", 0, 3], ["00", 4, 7], ["00", 8, 11], ["01", 0, 3], ["01", 4, 7], ["01", 8, 9]]
        sa = 100 * frame["n_static_kept"].sum() / frame["n_gt_static"].sum()
        da = 100 * frame["n_dynamic_removed"].sum() / frame["n_gt_dynamic"].sum()
        assert table.loc[cell, "SA"] == pytest.approx(sa) and table.loc[cell, "DA"] == pytest.approx(da)
    before = [(tmp / "lb" / f"toy-maps{s}").read_bytes() for s in (".csv", ".maps.csv.gz", ".scans.csv.gz")]
    said = build("lb", "runs-fresh", "--only-stale")  # a clone: every cell taken back, nothing runs
    assert "3 cell(s) taken from the committed" in said
    assert [(tmp / "lb" / f"toy-maps{s}").read_bytes() for s in (".csv", ".maps.csv.gz", ".scans.csv.gz")] == before
    assert check(tmp / "lb", [str(tmp / "toy-maps.toml")]) == []


def test_a_map_cell_runs_its_sequences_as_any_cell(toy):
    tmp, suite, build = toy
    plain = suite("toy-plain.toml", maps=False, rank="iou_final")
    build("lb-plain", "runs-plain", path=plain)
    mapped, bare = (next(c for c in expand_cells(load_suite(p), tmp / r, resolve=False) if c.id == "random")
                    for p, r in ((suite(), "runs/toy-maps"), (plain, "runs-plain/toy-plain")))
    pd.testing.assert_frame_equal(scan_counts(mapped.dir, ["00", "01"]), scan_counts(bare.dir, ["00", "01"]))
    assert mapped.fingerprint["code"] == bare.fingerprint["code"] and "maps" not in bare.fingerprint
    assert mapped.fingerprint["sha256"] != bare.fingerprint["sha256"]
    seq = mapped.folder / "seq_00"
    assert (seq / UNITS).is_file() and (seq / VIEWS).is_file() and not (bare.folder / "seq_00" / UNITS).exists()


def test_a_change_to_the_map_code_or_settings_asks_for_a_re_run(toy, monkeypatch):
    tmp, suite, _ = toy
    suite()
    real = fingerprint_mod._file_digest

    def edited(path, mtime_ns):  # as if mos4d_bench/maps/metrics.py had been edited
        return real(path, mtime_ns) + ("-edited" if path.endswith("maps/metrics.py") else "")

    monkeypatch.setattr(fingerprint_mod, "_file_digest", edited)
    said = check(tmp / "lb", [str(tmp / "toy-maps.toml")])
    assert len(said) == 3 and all("re-run (its map evaluation (code or [maps] settings) changed" in s for s in said)
    plain = load_suite(suite("toy-plain.toml", maps=False))
    before = [c.fingerprint for c in expand_cells(plain, tmp / "x", resolve=False)]
    monkeypatch.setattr(fingerprint_mod, "_file_digest", real)
    assert [c.fingerprint for c in expand_cells(plain, tmp / "x", resolve=False)] == before  # other suites: not
    assert check(tmp / "lb", [str(suite(match=0.1))]) != []  # a [maps] setting is part of it too
    suite()


def test_a_method_change_revalidates_a_map_cell_without_losing_its_maps(toy, monkeypatch):
    tmp, suite, _ = toy
    shutil.copytree(tmp / "lb", tmp / "lb-reval")
    real = fingerprint_mod._file_digest

    def edited(path, mtime_ns):  # as if baselines/trivial.py (static, random) had been edited
        return real(path, mtime_ns) + ("-edited" if path.endswith("baselines/trivial.py") else "")

    monkeypatch.setattr(fingerprint_mod, "_file_digest", edited)
    said = check(tmp / "lb-reval", [str(suite())])
    assert sorted(s.split(":")[0] for s in said) == ["toy-maps/random", "toy-maps/static"]
    assert all(": revalidate (its code changed" in s for s in said)
    res = CliRunner().invoke(app, ["leaderboard", "--revalidate", "--suites", str(suite()), "--out",
                                   str(tmp / "lb-reval"), "--runs", str(tmp / "runs-reval" / "x")])
    assert res.exit_code == 0, res.output
    assert check(tmp / "lb-reval", [str(suite())]) == []
    columns = ["SA", "DA", "AA", "HA", "SA_lo", "HA_hi", "n_static_removed", "n_dynamic_kept"]
    before, after = (pd.read_csv(tmp / d / "toy-maps.csv").set_index("cell")[columns] for d in ("lb", "lb-reval"))
    pd.testing.assert_frame_equal(after, before)
    units = [(tmp / d / "toy-maps.maps.csv.gz").read_bytes() for d in ("lb", "lb-reval")]
    assert units[0] == units[1]


def test_a_partial_map_cell_resumes_from_the_ledger(toy):
    tmp, suite, build = toy
    build("lb-part", "runs-p1", "--sequences", "00")
    ledger = tmp / "lb-part" / "toy-maps.partial"
    assert {p.name for p in ledger.rglob("*.json.gz")} == {"seq_00.json.gz"}
    record = json.loads(gzip.decompress((ledger / "random" / "seq_00.json.gz").read_bytes()))
    assert record["map_units"].startswith("unit,first_scan")
    build("lb-part", "runs-p2", "--only-stale", "-j", "2")  # a fresh clone: 00 from the ledger, 01 in a pool
    whole = pd.read_csv(tmp / "lb" / "toy-maps.csv").set_index("cell")
    part = pd.read_csv(tmp / "lb-part" / "toy-maps.csv").set_index("cell")
    columns = ["SA", "DA", "AA", "HA", "SA_lo", "DA_hi", "n_static_kept", "n_dynamic_kept", "iou_final"]
    pd.testing.assert_frame_equal(part[columns], whole[columns])
    assert not ledger.exists()


def test_maps_section_is_checked():
    base = {"name": "x", "version": 1, "dataset": {"root": "/d", "sequences": ["00"]}, "methods": [{"name": "static"}]}
    assert parse_suite({**base, "maps": {"block": 8}}).maps.block == 8
    assert parse_suite(base).maps is None
    for bad in ({"block": 0}, {"block": 2.5}, {"match": 0}, {"blocks": 3}):
        with pytest.raises(SuiteError, match=r"\[maps\]"):
            parse_suite({**base, "maps": bad})


def test_units_cover_the_run_scans_once(toy):
    tmp, _, _ = toy
    units = pd.read_csv(tmp / "lb" / "toy-maps.maps.csv.gz", dtype={"sequence": str})
    oracle = units[units["cell"] == "oracle"]
    assert oracle["n_scans"].tolist() == [4, 4, 4, 4, 4, 2]
    assert (oracle["n_dropped_as_moving"] == oracle["n_gt_dynamic"]).all()  # the oracle drops the dynamic points
    assert np.all(oracle["n_cleaned_points"] == oracle["n_accumulated_points"] - oracle["n_dropped_as_moving"])

