"""``leaderboard --check``: green while the committed tables match the code, red once a method's code changes."""

import textwrap

from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.method import METHODS
from mos4d_bench.testing import write_toy_sequence

METHOD = '''
import numpy as np

from mos4d_bench.method import Method
from mos4d_bench.types import StepOutput

RADIUS = {radius}  # {comment}


class Far(Method):
    name = "far"

    def step(self, observation):
        return StepOutput((np.linalg.norm(observation["points"][:, :3], axis=1) > RADIUS).astype(np.float32))
'''


def leaderboard_suites(tmp_path, root, body):
    """A suites folder holding ``mine-v1.toml`` (on the leaderboard) over the toy root, and the CLI's folders."""
    suites = tmp_path / "suites"
    suites.mkdir()
    (suites / "mine-v1.toml").write_text(textwrap.dedent(f"""
        name = "mine"
        version = 1
        [dataset]
        root = "{root}"
        sequences = ["00"]
        [report]
        leaderboard = true
        """) + textwrap.dedent(body))
    out, runs = tmp_path / "lb", tmp_path / "runs"
    return ["--suites-dir", str(suites), "--out", str(out)], out, runs


def test_check_turns_red_when_a_method_changes_without_a_rerun(tmp_path, monkeypatch):
    site = tmp_path / "site"
    site.mkdir()
    module = site / "farplugin.py"
    module.write_text(METHOD.format(radius=10.0, comment="first"))
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setitem(METHODS, "far", "farplugin:Far")
    root = write_toy_sequence(tmp_path / "data", n_scans=3, n_points=200)
    common, out, runs = leaderboard_suites(tmp_path, root, """
        [[methods]]
        name = "far"
        [[methods]]
        name = "static"
        """)
    assert CliRunner().invoke(app, ["leaderboard", *common, "--runs", str(runs)]).exit_code == 0
    green = CliRunner().invoke(app, ["leaderboard", *common, "--check"])
    assert green.exit_code == 0 and "is current" in green.output, green.output

    module.write_text(METHOD.format(radius=10.0, comment="a comment changes nothing that runs"))
    assert CliRunner().invoke(app, ["leaderboard", *common, "--check"]).exit_code == 0

    module.write_text(METHOD.format(radius=12.0, comment="first"))
    red = CliRunner().invoke(app, ["leaderboard", *common, "--check"])
    assert red.exit_code == 1 and "mine-v1/static" not in red.output
    assert "mine-v1/far: revalidate (its code changed" in red.output and "--revalidate --suites mine-v1" in red.output

    # Gathering without re-running shows the old numbers as stale; running again makes the table current.
    gathered = CliRunner().invoke(app, ["leaderboard", *common, "--runs", str(runs), "--gather-only"])
    assert gathered.exit_code == 0
    assert "| stale |" in (out / "mine-v1.md").read_text() or "stale" in (out / "mine-v1.csv").read_text()
    assert CliRunner().invoke(app, ["leaderboard", *common, "--runs", str(runs)]).exit_code == 0
    assert CliRunner().invoke(app, ["leaderboard", *common, "--check"]).exit_code == 0


def test_a_row_whose_model_has_no_weights_says_needs_training_and_stays_green_until_they_exist(tmp_path):
    root = write_toy_sequence(tmp_path / "data", n_scans=3, n_points=200)
    weights = tmp_path / "train" / "mine" / "best.pt"
    common, out, runs = leaderboard_suites(tmp_path, root, f"""
        [train.mine]
        method = "mos4d"
        data = "{root}"
        train = ["00"]
        val = ["00"]
        out = "{weights.parent}"
        seed = 0
        [[methods]]
        name = "mos4d"
        params = {{ weights = "{{train.mine}}" }}
        [[methods]]
        name = "static"
        """)
    assert CliRunner().invoke(app, ["leaderboard", *common, "--runs", str(runs)]).exit_code == 0
    table = (out / "mine-v1.md").read_text()
    assert "needs training" in table and "mos4d-bench train mos4d" in (out / "mine-v1.csv").read_text()
    assert CliRunner().invoke(app, ["leaderboard", *common, "--check"]).exit_code == 0

    weights.parent.mkdir(parents=True)
    weights.write_bytes(b"now there are weights")  # the row is out of date once they exist
    red = CliRunner().invoke(app, ["leaderboard", *common, "--check"])
    assert red.exit_code == 1 and "mine-v1/mos4d: run (its models have weights now)" in red.output


def test_check_from_a_folder_without_a_leaderboard_says_so_in_one_line(tmp_path):
    """Run outside the repository (or with a mistyped --out), --check names the folder instead of calling
    every table missing."""
    res = CliRunner().invoke(app, ["leaderboard", "--check", "--out", str(tmp_path / "nowhere")])
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert f"{tmp_path / 'nowhere'}: no such leaderboard folder" in res.output.replace("\n", "")
    assert "no committed table" not in res.output
