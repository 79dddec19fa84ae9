"""Sweep figures group their lines by what each cell ran at, not only by what its params name."""

import json

import pandas as pd
from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.testing import write_toy_sequence

SWEEP_BY_SETTING = """
name = "toy-sweep-setting"
version = 1
[dataset]
root = "{root}"
sequences = ["00"]
[report]
title = "Sweep over a setting the cells do not name"
columns = ["rank", "cell", "iou_final", "status"]
sweep = {{ x = "p", series = ["seed"] }}
[[methods]]
name = "random"
label = "default-seed"
grid = {{ p = [0.1, 0.5] }}
[[methods]]
name = "random"
label = "seed3"
params = {{ seed = 3 }}
grid = {{ p = [0.1, 0.5] }}
"""


def test_sweep_lines_group_by_the_settings_cells_ran_at(tmp_path):
    # Like Fig. 4, where mos4d's N and dt come from each model's weights, not from the cell's params:
    # the series column is filled from what the method reported it ran at.
    root = tmp_path / "data"
    write_toy_sequence(root, "00", n_scans=3, n_points=200)
    suite = tmp_path / "toy-sweep-setting.toml"
    suite.write_text(SWEEP_BY_SETTING.format(root=root))
    out = tmp_path / "lb"
    res = CliRunner().invoke(app, ["leaderboard", "--suites", str(suite), "--out", str(out),
                                   "--runs", str(tmp_path / "runs")])
    assert res.exit_code == 0, res.output
    table = pd.read_csv(out / "toy-sweep-setting.csv").set_index("cell")
    assert table.loc["default-seed_p=0.1", "param.seed"] == 0 and table.loc["seed3_p=0.5", "param.seed"] == 3
    assert json.loads(table.loc["default-seed_p=0.1", "settings"]) == {"p": 0.1, "seed": 0}
    assert (out / "toy-sweep-setting-sweep.png").is_file()

