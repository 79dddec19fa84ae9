"""``predictions:dir=``: a run's exported prediction folder replayed through the env scores exactly as the run did."""

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from mos4d_bench.cli.main import app
from mos4d_bench.datasets import open_sequence
from mos4d_bench.runner import run
from mos4d_bench.testing import write_toy_sequence

SAME = ("iou_final", "iou_online", "precision", "recall", "f1", "tp", "fp", "fn", "n_scans", "n_labeled_scans")


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("predictions")
    root = write_toy_sequence(tmp / "data", "00", n_scans=5, n_points=400)
    seq = open_sequence(root, "00")
    original = run("random:p=0.3,seed=2", seq, out=tmp / "orig", export_predictions=True, max_range=25.0)
    other = run("random:p=0.6,seed=5", seq, out=tmp / "other", export_predictions=True, max_range=25.0)
    return tmp, root, seq, original, other


def per_scan(folder):
    return pd.read_csv(folder / "per_scan.csv").drop(columns="latency_ms")


def test_replayed_predictions_score_like_the_run_that_wrote_them(toy):
    tmp, _, seq, original, _ = toy
    replay = run(f"predictions:dir={tmp / 'orig' / 'predictions'}", seq, out=tmp / "replay", max_range=25.0)
    assert {k: replay[k] for k in SAME} == {k: original[k] for k in SAME}
    for mode in ("online", "final"):
        assert replay[mode] == original[mode]  # counts and every breakdown (range bins here)
    assert replay["final"]["breakdown"]["range_m"]
    pd.testing.assert_frame_equal(per_scan(tmp / "replay"), per_scan(tmp / "orig"))
    # computed elsewhere: latency not measured, never the replay's time
    assert replay["latency_ms_p50"] is None and replay["hz"] is None and replay["latency_measured"] is False
    assert replay["method"]["imported"] is True and replay["method"]["timed"] is False
    assert pd.read_csv(tmp / "replay" / "per_scan.csv")["latency_ms"].isna().all()
    assert original["latency_measured"] is True and original["method"]["imported"] is False


def test_revised_folder_gives_the_final_labels(toy):
    tmp, _, seq, original, other = toy
    spec = f"predictions:dir={tmp / 'orig' / 'predictions'},revised={tmp / 'other' / 'predictions'}"
    both = run(spec, seq, max_range=25.0)
    assert both["iou_online"] == original["iou_final"] and both["online"] == original["online"]
    assert both["iou_final"] == other["iou_final"] and both["final"] == other["final"]
    assert both["iou_online"] != both["iou_final"]
    assert both["method"]["horizon"] == 1


def test_synthetic_world_breakdowns_by_speed_and_class(tmp_path):
    from mos4d_bench.sim import simulate

    root = simulate(tmp_path / "world", sequences=("00",), n_scans=3, azimuth=128, progress=False)
    seq = open_sequence(root, "00", format="synthetic")
    original = run("random:p=0.2,seed=1", seq, out=tmp_path / "orig", export_predictions=True)
    replay = run(f"predictions:dir={tmp_path / 'orig' / 'predictions'}", seq)
    assert {"speed_mps", "agent_class"} <= set(original["final"]["breakdown"])
    assert replay["final"] == original["final"] and replay["online"] == original["online"]


def copy_predictions(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst / "sequences" / "00" / "predictions"


def test_bad_folders_are_one_line_naming_the_file(toy):
    tmp, root, seq, _, _ = toy
    src = tmp / "orig" / "predictions"
    cases = {}
    missing = copy_predictions(src, tmp / "bad-missing")
    (missing / "000003.label").unlink()
    cases["missing"] = (tmp / "bad-missing", f"{missing}: no prediction for frame 000003")
    short = copy_predictions(src, tmp / "bad-short")
    values = np.fromfile(short / "000002.label", dtype=np.int32)
    values[:-1].tofile(short / "000002.label")
    cases["short"] = (tmp / "bad-short", f"{short / '000002.label'}: holds {len(values) - 1} predictions but scan "
                                         f"000002 has {len(values)} points")
    odd = copy_predictions(src, tmp / "bad-values")
    values = np.fromfile(odd / "000001.label", dtype=np.int32)
    values[7] = 300
    values.tofile(odd / "000001.label")
    cases["values"] = (tmp / "bad-values", f"{odd / '000001.label'}: 1 values are no semantickitti label ids "
                                           "(first at point 7: 300")
    cases["empty"] = (tmp / "data", "no NNNNNN.label prediction files")  # a folder without predictions
    runner = CliRunner()
    for name, (folder, message) in cases.items():
        res = runner.invoke(app, ["run", "--method", f"predictions:dir={folder}", "--data", str(root),
                                  "--sequence", "00", "--out", str(tmp / f"out-{name}")])
        assert res.exit_code == 2, (name, res.output)
        assert "Traceback" not in res.output
        lines = [line for line in res.output.splitlines() if line.startswith("error:")]
        assert len(lines) == 1 and message in " ".join(res.output.split()), (name, res.output)
    res = runner.invoke(app, ["run", "--method", "predictions:dir=/nope", "--data", str(root), "--out", str(tmp / "x")])
    assert res.exit_code == 2 and "/nope: no such folder" in res.output
    res = runner.invoke(app, ["run", "--method", "predictions", "--data", str(root), "--out", str(tmp / "x")])
    assert res.exit_code == 2 and "needs dir=PRED" in res.output


def test_score_keeps_its_messages(toy):
    """``score`` and the replay share one reader: the length check reads as it did."""
    tmp, root, _, _, _ = toy
    short = copy_predictions(tmp / "orig" / "predictions", tmp / "score-short")
    values = np.fromfile(short / "000004.label", dtype=np.int32)
    values[:-2].tofile(short / "000004.label")
    res = CliRunner().invoke(app, ["score", "--data", str(root), "--predictions", str(tmp / "score-short"),
                                   "--sequences", "00"])
    assert res.exit_code == 2 and "holds" in res.output and "labels" in res.output


def test_run_command_says_latency_not_measured_and_list_says_parameters_are_needed(toy):
    tmp, root, _, _, _ = toy
    res = CliRunner().invoke(app, ["run", "--data", str(root), "--sequence", "00", "--out", str(tmp / "cli-run"),
                                   "--method", f"predictions:dir={tmp / 'orig' / 'predictions'}"],
                             env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    rows = {line.split()[1]: line for line in res.output.splitlines() if line.strip().startswith("│ latency")
            or line.strip().startswith("│ hz")}
    assert set(rows) >= {"latency_ms_p50", "latency_ms_p99", "hz"}
    assert all("not measured" in line and "None" not in line for line in rows.values()), rows
    listing = CliRunner().invoke(app, ["list"], env={"COLUMNS": "200"})
    line = next(ln for ln in listing.output.splitlines() if "│ predictions " in ln)
    assert "needs parameters" in line and "ValueError" not in line
