"""Claim (iv): the synthetic table's ranking against a real suite's, as a rank correlation with an interval."""

import numpy as np
from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.report.real_ranking import _spearman
from mos4d_bench.testing import write_toy_sequence

SUITE = """
name = "{name}"
version = 1
[dataset]
root = "{root}"
sequences = ["00", "01"]
[report]
leaderboard = true
split = "test"
claims = ["{claim}"]
bootstrap = {{ block = 2, resamples = 300 }}
[[methods]]
name = "oracle"
[[methods]]
name = "static"
role = "baseline"
[[methods]]
name = "random"
label = "{low}"
role = "baseline"
params = {{ p = {p_low}, seed = 1 }}
[[methods]]
name = "sceneflow"
role = "proposed"
"""


def board(tmp_path, real_claim="real-ranking", **real):
    root = tmp_path / "data"
    write_toy_sequence(root, "00", n_scans=10, n_points=300)
    write_toy_sequence(root, "01", n_scans=10, n_points=300, seed=2)
    suites = tmp_path / "suites"
    suites.mkdir()
    (suites / "syn-v1.toml").write_text(SUITE.format(name="syn", root=root, claim="state-of-the-art", low="random",
                                                     p_low=0.2))
    (suites / "real-v1.toml").write_text(SUITE.format(name="real", root=root, claim=real_claim, low="random",
                                                      **{"p_low": 0.2, **real}))
    out = tmp_path / "lb"
    res = CliRunner().invoke(app, ["leaderboard", "--suites-dir", str(suites), "--out", str(out), "--runs",
                                   str(tmp_path / "runs")])
    assert res.exit_code == 0, res.output
    return (out / "claims.md").read_text()


def line(claims):
    return next(x for x in claims.splitlines() if x.startswith("| (iv)"))


def test_the_same_ranking_on_both_suites_holds_with_its_interval(tmp_path):
    text = line(board(tmp_path))
    assert "**holds**" in text and "Spearman rank correlation +1.000 [" in text
    assert "over 3 methods (syn-v1 -> real-v1" in text and "static 0.000 -> 0.000" in text


def test_without_a_real_suite_the_claim_is_not_run_and_says_what_it_needs(tmp_path):
    text = line(board(tmp_path, real_claim="none-here"))
    assert "**not run**" in text and "real-sample-v1 needs its data" in text


def test_spearman_ranks_each_row_with_ties_sharing_ranks():
    a = np.array([[0.1, 0.2, 0.3], [0.1, 0.2, 0.3], [0.0, 0.0, 0.5]])
    b = np.array([[1.0, 2.0, 3.0], [3.0, 2.0, 1.0], [0.0, 0.0, 0.9]])
    assert np.allclose(_spearman(a, b), [1.0, -1.0, 1.0])
