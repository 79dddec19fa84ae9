"""`mos4d-bench leaderboard` on toy suites: tables with provenance, sweep and comparison, claims, gather-only."""

import zipfile

import pandas as pd
from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.scoring.submission import check_submission_zip
from mos4d_bench.suites import parse_suite, run_suite
from mos4d_bench.testing import write_toy_sequence

SWEEP = """
name = "toy-sweep"
version = 2
description = "random's p against IoU, one line per seed"
[dataset]
root = "{root}"
sequences = ["00", "01"]
[report]
title = "Toy sweep"
paper = "Fig. 4"
columns = ["rank", "cell", "iou_final", "status"]
sweep = {{ x = "p", series = ["seed"] }}
compare = {{ suite = "{base}", label = "one-seq", columns = ["iou_final"] }}
[[methods]]
name = "random"
grid = {{ p = [0.1, 0.5], seed = [0, 1] }}
[[methods]]
name = "oracle"
"""

BASE = """
name = "toy-base"
version = 1
[dataset]
root = "{root}"
sequences = ["00"]
[[methods]]
name = "random"
grid = {{ p = [0.1, 0.5], seed = [0, 1] }}
"""


def test_leaderboard_writes_tables_plots_claims_and_index_then_gathers(tmp_path):
    root = tmp_path / "data"
    write_toy_sequence(root, "00", n_scans=3, n_points=200)
    write_toy_sequence(root, "01", n_scans=3, n_points=200, seed=2)
    base = tmp_path / "toy-base.toml"
    base.write_text(BASE.format(root=root))
    sweep = tmp_path / "toy-sweep.toml"
    sweep.write_text(SWEEP.format(root=root, base=base))
    out, runs = tmp_path / "lb", tmp_path / "runs"
    res = CliRunner().invoke(app, ["leaderboard", "--suites", f"{sweep},{base}", "--out", str(out),
                                   "--runs", str(runs)])
    assert res.exit_code == 0, res.output
    for name in ("toy-sweep.csv", "toy-sweep.md", "toy-sweep.png", "toy-sweep-sweep.png", "toy-base.md", "claims.md",
                 "README.md"):
        assert (out / name).is_file(), name
    md = (out / "toy-sweep.md").read_text()
    for text in ("# Toy sweep", "Fig. 4", "- dataset: `", "- code: git ", "torch ", "- date: 20", "version 2",
                 "| rank | cell | iou_final | iou_final_one-seq | delta_iou_final | fp_static_share | "
                 "fp_static_share_online | status |", "oracle (oracle)"):
        assert text in md, text
    table = pd.read_csv(out / "toy-sweep.csv")
    assert {"param.p", "param.seed", "iou_final_one-seq", "delta_iou_final"} <= set(table.columns)
    assert len(table) == 5 and (runs / "toy-sweep" / "random_p=0.1_seed=0" / "summary.json").is_file()
    assert (runs / "toy-sweep" / "sweep.png").is_file()  # the suite command draws the sweep too
    assert "| toy-sweep | Fig. 4 | 5/5 |" in (out / "README.md").read_text()

    again = CliRunner().invoke(app, ["leaderboard", "--suites", str(sweep), "--out", str(tmp_path / "lb2"),
                                     "--runs", str(runs), "--gather-only"])
    assert again.exit_code == 0, again.output
    assert pd.read_csv(tmp_path / "lb2" / "toy-sweep.csv")["iou_final"].tolist() == table["iou_final"].tolist()
    missing = CliRunner().invoke(app, ["leaderboard", "--suites", str(sweep), "--out", str(tmp_path / "lb3"),
                                       "--runs", str(tmp_path / "none"), "--gather-only"])
    assert missing.exit_code == 2 and "no results" in missing.output


CLAIM_HEADER = """
name = "{name}"
version = 1
[dataset]
root = "{root}"
sequences = ["00", "01"]
[report]
leaderboard = true
split = "{split}"
claims = ["{claim}"]
bootstrap = {{ block = 2, resamples = 300 }}
"""

CLAIM_METHODS = """
[[methods]]
name = "{proposed}"
label = "mine"
role = "proposed"
params = {proposed_params}
[[methods]]
name = "random"
label = "rival"
role = "baseline"
params = {{ p = 0.1, seed = 1 }}
[[methods]]
name = "oracle"
role = "baseline"
"""


def claims_from(tmp_path, tag, name, claim, methods, split="test"):
    """A default leaderboard of one toy suite serving ``claim`` with these ``[[methods]]``: claims.md and the table."""
    root = tmp_path / "data"
    if not root.exists():
        write_toy_sequence(root, "00", n_scans=8, n_points=300)
        write_toy_sequence(root, "01", n_scans=8, n_points=300, seed=2)
    folder = tmp_path / f"suites-{tag}"
    folder.mkdir()
    header = CLAIM_HEADER.format(name=name, root=root, split=split, claim=claim)
    (folder / f"{name}-v1.toml").write_text(header + methods)
    out = tmp_path / f"lb-{tag}"
    res = CliRunner().invoke(app, ["leaderboard", "--suites-dir", str(folder), "--out", str(out),
                                   "--runs", str(tmp_path / f"runs-{tag}")])
    assert res.exit_code == 0, res.output
    return (out / "claims.md").read_text(), (out / f"{name}-v1.md").read_text()


def claims_of(tmp_path, proposed, params, split="test"):
    methods = CLAIM_METHODS.format(proposed=proposed, proposed_params=params)
    return claims_from(tmp_path, f"{proposed}-{split}", "claim", "state-of-the-art", methods, split)


def test_claims_hold_only_when_the_paired_interval_excludes_zero(tmp_path):
    # The oracle is excluded as a rival; a perfect method beats the random rival on every resample.
    claims, table = claims_of(tmp_path, "oracle", "{}")
    assert "**holds**" in claims and "vs rival +" in claims and "on 16 test scans" in claims
    assert "intervals: 95% circular block bootstrap over scans: blocks of 2" in table and "widest half-width" in table
    # Random labels against random labels of another seed: no side wins on every resample.
    claims, _ = claims_of(tmp_path, "random", "{ p = 0.1, seed = 7 }")
    assert "**inconclusive**" in claims
    # Static (nothing moving) against random: worse on every resample.
    claims, _ = claims_of(tmp_path, "static", "{}")
    assert "**does not hold**" in claims


def test_claims_are_judged_on_test_suites_only(tmp_path):
    claims, _ = claims_of(tmp_path, "oracle", "{}", split="val")
    assert "**not run**" in claims and "none is on a test split" in claims


def test_submission_zip_is_laid_out_for_the_server(tmp_path):
    root = tmp_path / "data"
    write_toy_sequence(root, "11", n_scans=3, n_points=120)
    write_toy_sequence(root, "12", n_scans=2, n_points=100, seed=5)
    suite = parse_suite({"name": "sub", "version": 1, "dataset": {"root": str(root), "sequences": ["11", "12"]},
                         "run": {"export_predictions": True, "submission_zip": True},
                         "methods": [{"name": "random", "params": {"p": 0.3}}]})
    run_suite(suite, tmp_path / "out")
    path = tmp_path / "out" / "random" / "submission.zip"
    assert check_submission_zip(path, root, ["11", "12"]) == []
    names = zipfile.ZipFile(path).namelist()
    assert {"sequences/", "sequences/11/", "sequences/11/predictions/", "sequences/12/predictions/000001.label",
            "description.txt"} <= set(names)
    assert check_submission_zip(path, root, ["11", "13"]) == ["folder 'sequences/13/' missing",
                                                              "folder 'sequences/13/predictions/' missing"]

EXTRA = """
name = "extra"
version = 1
[dataset]
root = "{root}"
sequences = ["00"]
[report]
leaderboard = {on}
order = 5
[[methods]]
name = "static"
"""


def test_a_partial_build_keeps_the_other_tables_in_the_index_and_the_claims_it_cannot_rejudge(tmp_path):
    claims, _ = claims_of(tmp_path, "oracle", "{}")  # a default leaderboard with one claim suite, run
    folder, out = tmp_path / "suites-oracle-test", tmp_path / "lb-oracle-test"
    (folder / "extra-v1.toml").write_text(EXTRA.format(root=tmp_path / "data", on="false"))
    readme = tmp_path / "README.md"
    readme.write_text("# Project\n\nEvery suite (from [lb](lb-oracle-test/README.md)):\n\n"
                      "| suite | stale |\n|---|---|\n| x | y |\n\nAfter the table.\n")
    page = tmp_path / "docs" / "leaderboard.md"  # a second file with a copy, one folder down
    page.parent.mkdir()
    page.write_text("# Docs\n\nEvery suite (from [lb](../lb-oracle-test/README.md)):\n\n"
                    "| suite | stale |\n|---|---|\n| x | y |\n")
    # Only the new suite runs, in a fresh runs folder: the claim suite's runs are not there, its
    # committed per-scan counts are: the claims are judged again from them, to the same text.
    (out / "claims.md").write_text("outdated")
    res = CliRunner().invoke(app, ["leaderboard", "--suites-dir", str(folder), "--suites", "extra-v1", "--out",
                                   str(out), "--runs", str(tmp_path / "fresh-runs"), "--readme", str(page),
                                   "--readme", str(readme)])
    assert res.exit_code == 0, res.output
    assert str(page) in res.output.splitlines() and str(readme) in res.output.splitlines()  # both rewritten
    assert "[extra-v1.md](../lb-oracle-test/extra-v1.md)" in page.read_text()  # links from the page's folder
    readme.write_text(readme.read_text().replace("| extra |", "| stale |"))  # the one-file form refreshes it alone
    assert (out / "claims.md").read_text() == claims and "**holds**" in claims
    # Without them, that claim keeps its committed line (not judged on a part of its evidence); the others are judged.
    (out / "claim-v1.scans.csv.gz").unlink()
    line = next(ln for ln in claims.splitlines() if ln.startswith("| (i) "))
    (out / "claims.md").write_text(claims.replace(line, line.replace("**holds**", "**kept**")))
    res = CliRunner().invoke(app, ["leaderboard", "--suites-dir", str(folder), "--suites", "extra-v1", "--out",
                                   str(out), "--runs", str(tmp_path / "fresh-runs"), "--readme", str(readme)])
    assert res.exit_code == 0, res.output
    assert "kept as committed" in " ".join(res.output.split())
    assert (out / "claims.md").read_text() == claims.replace(line, line.replace("**holds**", "**kept**"))
    index = (out / "README.md").read_text()
    assert "| claim |" in index and "| extra |" in index  # the committed claim table stays listed, from its csv
    assert index.index("| extra |") < index.index("| claim |")  # ordered by [report] order
    copied = readme.read_text()
    assert copied.startswith("# Project\n\nEvery suite") and copied.endswith("\n\nAfter the table.\n")
    assert "[extra-v1.md](lb-oracle-test/extra-v1.md)" in copied and "| x | y |" not in copied
    assert "| extra |" in copied and "| stale |" not in copied  # refreshed again by --readme README.md alone
    # Without a kept claim suite, claims are judged again (here: nothing serves them, so 'not run').
    lone = CliRunner().invoke(app, ["leaderboard", "--suites-dir", str(folder), "--suites", "extra-v1", "--out",
                                    str(tmp_path / "lb-new"), "--runs", str(tmp_path / "fresh-runs")])
    assert lone.exit_code == 0 and "**not run**" in (tmp_path / "lb-new" / "claims.md").read_text()


TRANSFER_METHODS = """
[[methods]]
name = "oracle"
label = "mine_train=away"
role = "proposed:transfer"
[[methods]]
name = "random"
label = "mine_train=here"
role = "proposed:target"
params = { p = 0.5, seed = 3 }
[[methods]]
name = "random"
label = "rival_train=away"
role = "baseline:transfer"
params = { p = 0.1, seed = 1 }
[[methods]]
name = "random"
label = "rival_train=here"
role = "baseline:target"
params = { p = 0.3, seed = 1 }
"""


def test_generalization_claim_compares_the_transfer_with_untrained_rivals_and_the_target_training(tmp_path):
    claims, _ = claims_from(tmp_path, "transfer", "transfer", "generalization", TRANSFER_METHODS)
    line = next(ln for ln in claims.splitlines() if ln.startswith("| (ii) "))
    # A perfect transfer beats the rival that was not trained here on every resample ...
    assert "**holds**" in line and "trained on another domain: mine_train=away 1.0000" in line
    assert "without training on this domain vs rival_train=away +" in line
    # ... and the target-domain rows say what training here buys (paired) and what each method keeps.
    assert "trained here: mine_train=here 0." in line and "training here adds -" in line
    assert "random keeps " in line


def test_a_rebuild_says_which_cells_reproduce_the_committed_table(tmp_path):
    root = tmp_path / "data"
    write_toy_sequence(root, "00", n_scans=3, n_points=200)
    base = tmp_path / "toy-base.toml"
    base.write_text(BASE.format(root=root))
    out = tmp_path / "lb"

    def build(runs):
        res = CliRunner().invoke(app, ["leaderboard", "--suites", str(base), "--out", str(out), "--runs", str(runs)])
        assert res.exit_code == 0, res.output
        return " ".join(res.output.split())

    assert "reproduce the committed table" not in build(tmp_path / "runs-a")  # nothing committed yet
    # A clone re-running every cell from nothing gets the committed numbers.
    assert "4 of 4 cells reproduce the committed table" in build(tmp_path / "runs-b")
    # A committed number the code does not produce is named, with its change.
    table = pd.read_csv(out / "toy-base.csv")
    cell = table["cell"].iloc[0]
    table.loc[0, "iou_final"] += 0.05
    table.to_csv(out / "toy-base.csv", index=False)
    said = build(tmp_path / "runs-c")
    assert "3 of 4 cells reproduce" in said and f"changed: {cell} iou_final" in said and "(-0.0500)" in said


SHIFT = """
name = "shift"
version = 1
[dataset]
root = "{root}"
sequences = ["00", "01"]
[report]
leaderboard = true
order = 50
compare = {{ suite = "claim-v1", label = "before", columns = ["iou_final"] }}
[[methods]]
name = "oracle"
role = "baseline"
"""


def test_a_partial_build_of_a_suite_comparing_with_another_keeps_that_ones_committed_table(tmp_path):
    claims, _ = claims_of(tmp_path, "oracle", "{}")
    folder, out = tmp_path / "suites-oracle-test", tmp_path / "lb-oracle-test"
    (folder / "shift-v1.toml").write_text(SHIFT.format(root=tmp_path / "data"))
    res = CliRunner().invoke(app, ["leaderboard", "--suites-dir", str(folder), "--suites", "shift-v1", "--out",
                                   str(out), "--runs", str(tmp_path / "runs-oracle-test")])
    assert res.exit_code == 0, res.output
    assert "iou_final_before" in (out / "shift-v1.md").read_text()  # the compared suite's runs were read ...
    index = (out / "README.md").read_text()
    assert "| claim |" in index and "| shift |" in index  # ... and its committed table stays in the index
    assert (out / "claims.md").read_text() == claims
