"""``semantic-movable:dir=``: imported semantic labels mapped to moving, with the prediction files' checks."""

import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from mos4d_bench.cli.main import app
from mos4d_bench.datasets import open_sequence
from mos4d_bench.method import make_method
from mos4d_bench.runner import run
from mos4d_bench.testing import CAR, MOVING_CAR, ROAD, write_toy_sequence


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("semantic")
    root = write_toy_sequence(tmp / "data", "00", n_scans=4, n_points=400)
    # "a perfect semantic segmenter": the ground-truth semantic ids, laid out as semantic predictions
    pred = tmp / "pred" / "sequences" / "00" / "predictions"
    shutil.copytree(root / "sequences" / "00" / "labels", pred)
    return tmp, root, pred


def test_perfect_semantics_score_like_the_movable_oracle(toy):
    tmp, root, _ = toy
    seq = open_sequence(root, "00")
    imported = run(f"semantic-movable:dir={tmp / 'pred'}", seq)
    oracle = run("movable", seq)
    for key in ("iou_final", "iou_online", "tp", "fp", "fn"):
        assert imported[key] == oracle[key], key
    assert imported["final"] == oracle["final"]
    assert imported["method"]["imported"] and not imported["method"]["oracle"] and imported["latency_ms_p50"] is None
    assert oracle["method"]["oracle"]


def test_movable_classes_are_moving_whatever_their_motion(toy, tmp_path):
    tmp, root, _ = toy
    n = len(open_sequence(root, "00")[0])
    pred = tmp_path / "p" / "sequences" / "00" / "predictions"
    pred.mkdir(parents=True)
    values = np.full(n, ROAD, np.int32)
    values[:3] = [CAR, MOVING_CAR, 30]  # parked car, moving car, person
    values[3] = 44 | (7 << 16)  # an instance id in the upper 16 bits is ignored
    for frame in range(4):
        values.tofile(pred / f"{frame:06d}.label")
    method = make_method(f"semantic-movable:dir={tmp_path / 'p'}")
    from mos4d_bench.method import SequenceInfo

    method.reset(SequenceInfo(name="00", n_scans=4, scan_period=0.1, has_poses=True))
    scores = method.step({"points": np.zeros((n, 4), np.float32), "scan_index": np.int64(2)}).scores
    assert scores[:4].tolist() == [1.0, 1.0, 1.0, 0.0] and scores[4:].sum() == 0
    only_cars = make_method(f"semantic-movable:dir={tmp_path / 'p'},ids=10")
    only_cars.reset(SequenceInfo(name="00", n_scans=4, scan_period=0.1, has_poses=True))
    assert only_cars.step({"points": np.zeros((n, 4)), "scan_index": 0}).scores[:3].tolist() == [1.0, 0.0, 0.0]


def test_bad_semantic_folders_are_one_line_naming_the_file(toy, tmp_path):
    tmp, root, pred = toy
    cases = {}
    for name in ("missing", "short", "values"):
        shutil.copytree(tmp / "pred", tmp_path / name)
    folder = tmp_path / "missing" / "sequences" / "00" / "predictions"
    (folder / "000001.label").unlink()
    cases["missing"] = f"{folder}: no prediction for frame 000001"
    folder = tmp_path / "short" / "sequences" / "00" / "predictions"
    values = np.fromfile(folder / "000002.label", dtype=np.int32)
    values[:10].tofile(folder / "000002.label")
    cases["short"] = f"{folder / '000002.label'}: holds 10 predictions but scan 000002 has {len(values)} points"
    folder = tmp_path / "values" / "sequences" / "00" / "predictions"
    values = np.fromfile(folder / "000003.label", dtype=np.int32)
    values[5:9] = 2  # a learning-map class index, not a raw id
    values.tofile(folder / "000003.label")
    cases["values"] = f"{folder / '000003.label'}: 4 values are no known label ids (first at point 5: 2; expected raw"
    runner = CliRunner()
    for name, message in cases.items():
        res = runner.invoke(app, ["run", "--method", f"semantic-movable:dir={tmp_path / name}", "--data", str(root),
                                  "--sequence", "00", "--out", str(tmp_path / f"out-{name}")])
        assert res.exit_code == 2 and "Traceback" not in res.output, (name, res.output)
        assert message in " ".join(res.output.split()), (name, res.output)
    for spec, message in ((f"semantic-movable:dir={tmp / 'pred'},weights=semantic_urban", "not both"),
                          (f"semantic-movable:dir={tmp_path}/nope", "no such folder"),
                          (f"semantic-movable:dir={tmp / 'pred'},k=3", "only apply with weights")):
        res = runner.invoke(app, ["run", "--method", spec, "--data", str(root), "--out", str(tmp_path / "x")])
        assert res.exit_code == 2 and message in res.output, (spec, res.output)
