"""The paper's published rows beside the SemanticKITTI and Apollo suites' own (toy data): marked, unranked, compared."""

from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.report.published import MARK, load_published, published_rows
from mos4d_bench.report.suite_report import LeaderboardError, check_report
from mos4d_bench.suites import load_suite
from mos4d_bench.testing import write_toy_sequence

REPO = Path(__file__).resolve().parents[2]

APOLLO_TOY = """
include = "{apollo}"
name = "apollo-toy"
[dataset]
root = "{root}"
frames = {{ "02" = [0, 3], "03" = [0, 3] }}
[[methods]]
name = "static"
[[methods]]
name = "mos4d"
"""


def test_the_data_file_holds_tables_one_and_two_with_their_citation():
    table1 = {r["system"]: r["iou_percent"] for r in published_rows("semantickitti-table1")}
    assert table1 == {"SalsaNext (movable classes)": 4.4, "SceneFlow": 4.8, "SpSequenceNet": 43.2, "LMNet": 58.3,
                      "KPConv": 60.9, "LMNet+AutoMOS+Extra": 62.3, "4DMOS": 65.2}
    table2 = {r["system"]: r["iou"] for r in published_rows("apollo-table2")}
    assert table2 == {"LMNet": 0.169, "LMNet+AutoMOS": 0.457, "LMNet+AutoMOS+Fine-Tuned": 0.659, "4DMOS": 0.731}
    for row in published_rows("semantickitti-table1") + published_rows("apollo-table2"):
        assert "Mersch et al." in row["citation"] and "RA-L 7(3), 2022" in row["citation"]
    assert published_rows("apollo-table2")[0]["citation"].endswith("Table II")
    assert load_published()["version"] == 1


def test_suites_opt_in_and_unknown_tables_are_errors(tmp_path):
    def published(name):
        return check_report(load_suite(REPO / "suites" / f"{name}.toml")).published

    assert published("semantickitti-val-v1") == "semantickitti-table1"
    assert published("apollo-v1") == "apollo-table2"
    assert published("synthetic-benchmark-v2") is None
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "bad"\nversion = 1\n[dataset]\nroot = "r"\nsequences = ["00"]\n[report]\n'
                   'published = "table-9"\n[[methods]]\nname = "static"\n')
    with pytest.raises(LeaderboardError, match="unknown published table 'table-9'.*semantickitti-table1"):
        check_report(load_suite(bad))


def table_rows(md: str) -> list[str]:
    return [line for line in md.splitlines() if line.startswith("| ")]


def test_semantickitti_suite_table_carries_the_published_rows(tmp_path):
    root = write_toy_sequence(tmp_path / "kitti", "08", n_scans=3, n_points=300)
    out, runs = tmp_path / "lb", tmp_path / "runs"
    res = CliRunner().invoke(app, ["leaderboard", "--suites", "semantickitti-val-v1", "--data", str(root),
                                   "--out", str(out), "--runs", str(runs)])
    assert res.exit_code == 0, res.output
    md = (out / "semantickitti-val-v1.md").read_text()
    rows = table_rows(md)
    main = rows[:rows.index(next(r for r in rows if r.startswith("| system |")))]
    published = [r for r in main if MARK in r]
    assert len(published) == 7 and all(r.startswith("|  |") for r in published)  # unranked
    assert "| 4DMOS (published, not run here) | 0.6520 |" in md
    ranked = [r for r in main[1:] if MARK not in r]
    assert [int(r.split("|")[1]) for r in ranked] == list(range(1, len(ranked) + 1))
    assert main.index(published[0]) > main.index(ranked[-1])  # after every row run here
    # sceneflow ran here: both appear, with the difference
    board = pd.read_csv(out / "semantickitti-val-v1.csv").set_index("cell")
    here = board.loc["sceneflow", "iou_final"]
    line = next(r for r in rows if r.startswith("| SceneFlow | 0.0480 (4.8 %) |"))
    assert f"| sceneflow | {here:.4f} | {here - 0.048:+.4f} |" in line
    assert "| SpSequenceNet | 0.4320 (43.2 %) | not run here |" in md
    assert "Mersch et al." in md and "Table I" in md
    compared = pd.read_csv(out / "semantickitti-val-v1-published.csv")
    assert compared.loc[compared["system"] == "SceneFlow", "difference"].iloc[0] == pytest.approx(here - 0.048)
    # never in the suite's data: the CSV, the claims and the index hold the rows run here only
    assert not board.index.str.contains("published").any()
    assert MARK not in (out / "README.md").read_text()


def test_apollo_suite_table_compares_mos4d_with_the_paper(tmp_path):
    root = tmp_path / "apollo"
    write_toy_sequence(root, "02", n_scans=3, n_points=300)
    write_toy_sequence(root, "03", n_scans=3, n_points=300, seed=3)
    suite = tmp_path / "apollo-toy.toml"
    suite.write_text(APOLLO_TOY.format(apollo=REPO / "suites" / "apollo-v1.toml", root=root))
    out, runs = tmp_path / "lb", tmp_path / "runs"
    res = CliRunner().invoke(app, ["leaderboard", "--suites", str(suite), "--out", str(out), "--runs", str(runs)])
    assert res.exit_code == 0, res.output
    md = (out / "apollo-toy.md").read_text()
    assert sum(MARK in r for r in table_rows(md)) == 4
    board = pd.read_csv(out / "apollo-toy.csv").set_index("cell")
    assert board.loc["mos4d", "status"] == "ok"
    here = board.loc["mos4d", "iou_final"]
    assert f"| 4DMOS | 0.7310 (73.1 %) | mos4d | {here:.4f} | {here - 0.731:+.4f} |" in md
    assert "| LMNet | 0.1690 (16.9 %) | not run here |" in md and "Table II" in md
