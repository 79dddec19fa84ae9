"""`weights=NAME` takes a shipped model by file name or stem for every learned method; a plain method runs the
model of its Table I row; a name that is not shipped is one line listing the shipped ones."""

import json

import pytest
from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.method import make_method
from mos4d_bench.testing import write_toy_sequence


@pytest.mark.parametrize("method, name, default", [
    ("mos4d", "mos4d_urban_dr", "mos4d_urban_dr.pt"),
    ("lmnet", "lmnet_urban_long", "lmnet_urban_long.pt"),
    ("semantic-movable", "semantic_urban", "semantic_urban"),
])
def test_shipped_models_by_name_and_as_the_default(method, name, default):
    plain = make_method(method)
    assert plain.params()["weights"].endswith(f"/{default}") and plain.param_sources()["weights"] == "default"
    for given in {name, default}:
        named = make_method(f"{method}:weights={given}")
        assert named.params()["weights"] == plain.params()["weights"]
        assert named.params()["weights_sha256"] == plain.params()["weights_sha256"]
    res = CliRunner().invoke(app, ["describe", method, "--json"])
    assert res.exit_code == 0 and default in json.loads(res.stdout)["shipped_weights"]


def test_a_shipped_name_runs_and_an_unknown_one_lists_the_shipped(tmp_path):
    root = write_toy_sequence(tmp_path / "data", "00", n_scans=3, n_points=300)
    runner = CliRunner()
    res = runner.invoke(app, ["run", "--method", "mos4d:weights=mos4d_urban_long.pt", "--data", str(root),
                              "--sequence", "00", "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["method"]["params"]["weights"].endswith("methods/mos4d/weights/mos4d_urban_long/mos4d_urban_long.pt")
    for spec in ("mos4d:weights=mos4d_urban_longer", "lmnet:weights=lmnet_nope"):
        res = runner.invoke(app, ["run", "--method", spec, "--data", str(root), "--sequence", "00",
                                  "--out", str(tmp_path / "bad")])
        assert res.exit_code == 2 and "Traceback" not in res.output
        assert "not found (shipped: " in res.output and "_urban_long.pt" in res.output
