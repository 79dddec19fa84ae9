"""``mos4d-bench list`` and ``info`` on data written by the writer."""

import json

from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.testing import write_toy_sequence

runner = CliRunner()


def test_list_shows_datasets():
    result = runner.invoke(app, ["list"])
    assert result.exit_code == 0, result.output
    for name in ("semantickitti", "apollo", "generic"):
        assert name in result.output


def test_list_keeps_long_names_whole_in_a_pipe(monkeypatch):
    """Piped (``mos4d-bench list | grep``), no entry is cut to 80 columns: the table is as wide as its rows."""
    import mos4d_bench.cli.data as data

    long_name = "a-format-whose-name-is-long-" * 4
    long_entry = "some_outside_package.readers.with_a_deep_module_path:" + "VeryLongSequenceReaderClass" * 3
    monkeypatch.setattr(data, "available_datasets", lambda: {long_name: long_entry})
    monkeypatch.setattr(data, "available_methods", lambda: {"static": "mos4d_bench.baselines.trivial:StaticMethod"})
    monkeypatch.delenv("COLUMNS", raising=False)
    result = runner.invoke(app, ["list"])  # CliRunner's stdout is no terminal, as a pipe's
    assert result.exit_code == 0, result.output
    assert long_name in result.output and long_entry in result.output, result.output
    for suite in data.suites_dir().glob("*.toml"):
        assert str(suite) in result.output


def test_info_json(tmp_path):
    root = write_toy_sequence(tmp_path, "08", n_scans=4, n_points=1000)
    result = runner.invoke(app, ["info", str(root), "--sequence", "08", "--json"])
    assert result.exit_code == 0, result.output
    stats = json.loads(result.output)
    assert stats["scans"] == 4
    assert stats["points_per_scan"] == {"min": 1000, "median": 1000.0, "max": 1000}
    # toy world: 3 % unlabeled noise, a 12 % moving box
    assert stats["labels"] == {"ignored": 120, "static": 3400, "moving": 480,
                               "moving_fraction_of_labeled": 480 / 3880}
    assert stats["time_span_s"] == 0.30000000000000004 or abs(stats["time_span_s"] - 0.3) < 1e-12
    assert stats["pose_source"]["file"].endswith("poses.txt")


def test_info_table_and_bad_root(tmp_path):
    root = write_toy_sequence(tmp_path, "00", n_scans=2, n_points=100)
    result = runner.invoke(app, ["info", str(root)])
    assert result.exit_code == 0 and "points_per_scan" in result.output
    result = runner.invoke(app, ["info", str(tmp_path / "nope")])
    assert result.exit_code == 2 and "no such sequence folder" in result.output
