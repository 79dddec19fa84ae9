"""Bad input at the command line: one clear line naming the file or value, exit 2, no traceback."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.datasets.writer import SequenceWriter
from mos4d_bench.testing import write_toy_sequence

runner = CliRunner()


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return write_toy_sequence(tmp_path_factory.mktemp("toy"), n_scans=4, n_points=200)


def one_error_line(result, *expected):
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(lines) == 1, result.output
    for text in expected:
        assert text in lines[0], (text, lines[0])


def test_info_bad_inputs(root, tmp_path):
    one_error_line(runner.invoke(app, ["info", str(tmp_path / "nowhere")]), "nowhere", "no such sequence folder")
    bad = tmp_path / "bad"
    write_toy_sequence(bad, n_scans=2, n_points=50)
    (bad / "sequences" / "00" / "calib.txt").unlink()
    one_error_line(runner.invoke(app, ["info", str(bad)]), "calib.txt")
    truncated = tmp_path / "truncated"
    write_toy_sequence(truncated, n_scans=2, n_points=50)
    scan = truncated / "sequences" / "00" / "velodyne" / "000001.bin"
    scan.write_bytes(scan.read_bytes()[:-3])
    one_error_line(runner.invoke(app, ["info", str(truncated)]), "000001.bin")
    one_error_line(runner.invoke(app, ["info", str(root), "--format", "kitty"]), "unknown dataset format 'kitty'",
                   "semantickitti")


def test_unknown_synthetic_names_list_the_known_ones(tmp_path):
    result = runner.invoke(app, ["info", "urbn", "--format", "synthetic"])
    one_error_line(result, "'urbn'", "default, tiny", "park-vlp16")


def test_method_parameter_typos_and_bad_values_are_named(root, tmp_path):
    common = ["run", "--data", str(root), "--out", str(tmp_path / "o")]
    one_error_line(runner.invoke(app, common + ["--method", "random:q=0.1"]), "no parameter 'q'", "p, seed")
    one_error_line(runner.invoke(app, common + ["--method", "random:p=lots"]), "p='lots'", "float")
    one_error_line(runner.invoke(app, common + ["--method", "nosuch"]), "unknown method 'nosuch'", "oracle")


def test_score_takes_frames_like_run(root, tmp_path):
    out = tmp_path / "run"
    res = runner.invoke(app, ["run", "--method", "oracle", "--data", str(root), "--frames", "1:3", "--out", str(out),
                              "--export-predictions"])
    assert res.exit_code == 0, res.output
    pred = out / "predictions"
    one_error_line(runner.invoke(app, ["score", "--data", str(root), "--predictions", str(pred), "--sequences", "00"]),
                   "no prediction for frame 000000")
    res = runner.invoke(app, ["score", "--data", str(root), "--predictions", str(pred), "--sequences", "00",
                              "--frames", "1:3", "--json"])
    assert res.exit_code == 0, res.output
    scored = json.loads(res.output)
    assert scored["n_scans"] == 2 and scored["iou"] == 1.0


def test_frames_past_the_end_say_so(root, tmp_path):
    res = runner.invoke(app, ["run", "--method", "static", "--data", str(root), "--frames", "2:99",
                              "--out", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    assert "warning:" in res.output and "reach past the available frames 0..3" in res.output
    one_error_line(runner.invoke(app, ["run", "--method", "static", "--data", str(root), "--frames", "50:99",
                                       "--out", str(tmp_path / "o2")]), "no scans in frames [50, 99)")


def test_unlabeled_data_reports_no_iou(tmp_path):
    rng = np.random.default_rng(0)
    with SequenceWriter(tmp_path / "data", "00") as writer:
        for i in range(3):
            writer.add(rng.normal(size=(100, 3)).astype(np.float32), np.eye(4), 0.1 * i)
    out = tmp_path / "o"
    res = runner.invoke(app, ["run", "--method", "random", "--data", str(tmp_path / "data"), "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "n/a (no labelled scans)" in res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["iou_final"] is None and summary["iou_online"] is None and summary["n_labeled_scans"] == 0


def test_suite_help_keeps_brackets_and_shows_no_bool_metavars():
    res = runner.invoke(app, ["suite", "--help"], env={"COLUMNS": "200"})
    assert res.exit_code == 0
    assert "[train]" in res.output and "mos4d-bench[ray]" in res.output and "<bool>" not in res.output


def test_bad_suite_and_leaderboard_inputs(tmp_path):
    one_error_line(runner.invoke(app, ["suite", "nosuch-v9", "--out", str(tmp_path / "o")]), "no suite 'nosuch-v9'")
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nversion = 1\n[dataset]\nsequences = ["00"]\n')
    one_error_line(runner.invoke(app, ["suite", str(bad), "--out", str(tmp_path / "o")]), "bad.toml", "no [[methods]]")
    one_error_line(runner.invoke(app, ["leaderboard", "--suites", "nosuch-v9", "--out", str(tmp_path / "lb")]),
                   "no suite 'nosuch-v9'")


def test_a_failed_run_keeps_its_rows_and_says_it_failed(root, tmp_path, monkeypatch):
    from mos4d_bench.baselines.trivial import RandomMethod

    calls = {"n": 0}
    real = RandomMethod.step

    def flaky(self, observation):
        calls["n"] += 1
        if calls["n"] == 3:
            raise ValueError("the model fell over")
        return real(self, observation)

    monkeypatch.setattr(RandomMethod, "step", flaky)
    out = tmp_path / "o"
    one_error_line(runner.invoke(app, ["run", "--method", "random", "--data", str(root), "--out", str(out)]),
                   "the model fell over")
    assert not (out / "summary.json").exists() and not (out / "per_scan.csv").exists()
    error = json.loads((out / "error.json").read_text())
    assert error["status"] == "failed" and error["rows_written"] == 2
    assert len((out / "per_scan.csv.partial").read_text().splitlines()) == 1 + 2  # header + the two scans done
    monkeypatch.setattr(RandomMethod, "step", real)
    res = runner.invoke(app, ["run", "--method", "random", "--data", str(root), "--out", str(out)])
    assert res.exit_code == 0 and (out / "summary.json").is_file() and not (out / "error.json").exists()


def test_piped_runs_print_progress_lines(root, tmp_path):
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-m", "mos4d_bench", "run", "--method", "static", "--data", str(root),
                          "--out", str(tmp_path / "o")], capture_output=True, text=True, check=True)
    assert "static on 00 4/4" in res.stderr


def test_every_command_says_bad_input_on_stderr_the_same_way(root, tmp_path):
    """simulate, sim-preview, realism, describe and convert print their one line like the rest: on stderr, as error:."""
    unlabeled = tmp_path / "unlabeled"
    with SequenceWriter(unlabeled, "00") as writer:
        writer.add(np.zeros((10, 3), np.float32), np.eye(4), 0.0)
    cases = [
        (["simulate", str(tmp_path / "w"), "--domain", "moon"], "unknown domain"),
        (["simulate", str(tmp_path / "w"), "--sequences", "12-10"], "sequence range '12-10' runs backwards"),
        (["sim-preview", str(unlabeled), "--sequence", "00"], "has no labels to colour by"),
        (["realism", str(tmp_path / "nowhere")], "nowhere"),
        (["describe", "nosuch"], "unknown method 'nosuch'"),
        (["convert", str(tmp_path / "nowhere"), "-f", "semantickitti", "-o", str(tmp_path / "out"), "-s", "00"],
         "nowhere"),
    ]
    for args, expected in cases:
        result = runner.invoke(app, args)
        one_error_line(result, expected)
        assert result.stdout == "" and result.stderr.startswith("error:"), (args, result.stdout, result.stderr)
