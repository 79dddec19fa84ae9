"""``mos4d-bench train semantic-movable``: a SalsaNext semantic model folder that ``semantic-movable`` runs.

Tiny settings throughout (8 x 64 range images, 32-column crops, a few steps): the trainer's
plumbing, its arithmetic on hand-made arrays, resume, shipping and the models file.
"""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from mos4d_bench.baselines import semantic_data as st
from mos4d_bench.baselines import semantic_train
from mos4d_bench.baselines.range_image.projection import RangeProjection
from mos4d_bench.baselines.semantic_salsanext import SemanticSalsaNext
from mos4d_bench.cli import app
from mos4d_bench.datasets import open_sequence
from mos4d_bench.env import ReplayEnv
from mos4d_bench.labels import LABEL_NAMES
from mos4d_bench.method import make_method
from mos4d_bench.provenance import file_sha256
from mos4d_bench.runner import run
from mos4d_bench.testing import write_toy_sequence
from mos4d_bench.training import trainers
from mos4d_bench.training.ship import main as ship_main
from mos4d_bench.training.ship import ship

TINY = ["H=8", "W=64", "fov_up=20", "fov_down=-45", "crop=32", "batch=2", "save_every=100"]
GEOMETRY = {"H": 8, "W": 64, "fov_up": 20.0, "fov_down": -45.0}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("semantic-train")
    write_toy_sequence(root, "00", n_scans=6, n_points=600, seed=0, box_speed=15.0)
    write_toy_sequence(root, "01", n_scans=4, n_points=600, seed=1, box_speed=15.0)
    return root


def cli_train(root, out, *extra, params=TINY):
    args = ["train", "semantic-movable", "--data", str(root), "--train", "00", "--val", "01", "--out", str(out),
            "--seed", "3", "--epochs", "2"]
    for p in params:
        args += ["--param", p]
    return CliRunner().invoke(app, args + list(extra))


@pytest.fixture(scope="module")
def trained(data, tmp_path_factory, one_thread):
    out = tmp_path_factory.mktemp("semantic-run") / "run"
    result = cli_train(data, out)
    assert result.exit_code == 0, result.output
    return out, json.loads((out / "best.json").read_text())


def pixel_truth(root, sequence):
    """Per-class labelled pixels of a sequence, projected here independently of the trainer's cache."""
    projection = RangeProjection(**GEOMETRY, convention="lmnet")
    counts = np.zeros(st.N_CLASSES, np.int64)
    for scan in open_sequence(root, sequence):
        proj = projection.project(scan.points4())
        classes = np.array([st.LEARNING_MAP[int(i)] for i in scan.semantic[proj.index[proj.mask]]])
        counts += np.bincount(classes, minlength=st.N_CLASSES)
    counts[0] = 0  # unlabeled: ignored
    return counts


def test_training_writes_a_model_folder_and_a_card_computed_from_the_run(data, trained):
    out, card = trained
    for name in ("best.pt", "arch_cfg.yaml", "data_cfg.yaml", "best.md", "best.json", "last.pt", "curves.csv"):
        assert (out / name).is_file(), name
    assert card["finished"] and card["steps"] == 6 and card["epochs"] == 2  # 6 scans, batch 2, 2 epochs
    assert "mos4d-bench train semantic-movable" in card["command"] and len(card["sittings"]) == 1
    counts = pixel_truth(data, "00")
    opt = card["optimisation"]
    assert [opt["train_pixels_per_class"][n] for n in st.CLASS_NAMES] == counts.tolist()
    np.testing.assert_allclose([opt["class_weights"][n] for n in st.CLASS_NAMES], st.class_weights(counts), rtol=1e-6)
    # the toy world holds road, building and (moving) cars: the other 16 classes are absent from validation
    assert set(card["val_classes_absent"]) == set(st.CLASS_NAMES[1:]) - {"car", "road", "building"}
    present = [v for v in card["val_iou_pixels_per_class"].values() if v is not None]
    assert len(present) == 3 and card["val_miou_pixels"] == pytest.approx(np.mean(present))
    assert 0.0 <= card["val_miou_points_knn"] <= 1.0 and 0.0 <= card["val_moving_iou_points"] <= 1.0
    moving_points = sum(int((s.labels == 1).sum()) for s in open_sequence(data, "01"))
    counts = card["val_moving_counts"]
    assert counts["tp"] + counts["fn"] == moving_points > 0  # every validation point was scored
    bundle = torch.load(out / "best.pt", weights_only=True)
    assert bundle["config"]["H"] == 8 and bundle["classes"] == st.LEARNING_MAP_INV
    assert bundle["meta"]["val_miou_points_knn"] == card["val_miou_points_knn"]
    assert "mos4d-bench train semantic-movable" in (out / "best.md").read_text()


def test_semantic_movable_runs_the_trained_weights_through_the_env(data, trained, one_thread):
    out, card = trained
    spec = f"semantic-movable:weights={out / 'best.pt'}"
    method = make_method(spec)
    params = method.params()
    assert {k: params[k] for k in GEOMETRY} == GEOMETRY and params["knn"] is True
    assert method.param_sources()["H"] == "weights"
    seq = open_sequence(data, "01")
    env = ReplayEnv(sequence=seq)
    method.reset(env.sequence_info)
    obs, _ = env.reset()
    raw_ids, steps = set(st.LEARNING_MAP_INV.values()) - {0}, 0
    while True:
        ids = method.semantic(obs)
        assert len(ids) == len(obs["points"]) and set(ids.tolist()) <= raw_ids  # kNN never votes unlabeled
        output = method.step(obs)
        assert set(np.unique(output.scores).tolist()) <= {0.0, 1.0}
        obs, _, done, _, _ = env.step(output)
        steps += 1
        if done:
            break
    assert steps == len(seq)
    summary = run(spec, seq)  # the harness scores what the card's moving IoU counted
    assert {k: summary[k] for k in ("tp", "fp", "fn")} == card["val_moving_counts"]
    assert summary["iou_final"] == pytest.approx(card["val_moving_iou_points"]) and summary["n_scans"] == len(seq)


def test_a_budget_stop_resumes_where_it_stopped_and_matches_the_straight_run(data, trained, tmp_path):
    straight, _ = trained
    out = tmp_path / "run"
    first = cli_train(data, out, "--param", "budget_s=0.0001")
    assert first.exit_code == 0 and '"finished": false' in first.output, first.output
    assert torch.load(out / "last.pt", weights_only=True)["global_step"] == 1 and not (out / "best.json").exists()
    second = cli_train(data, out, "--resume", "--param", "point_eval=false")
    assert second.exit_code == 0 and (out / "best.json").is_file(), second.output
    card = json.loads((out / "best.json").read_text())
    assert card["steps"] == 6 and [(s["from_step"], s["to_step"]) for s in card["sittings"]] == [(0, 1), (1, 6)]
    assert card["val_miou_points_knn"] is None
    a = torch.load(straight / "last.pt", weights_only=True)["model"]
    b = torch.load(out / "last.pt", weights_only=True)["model"]
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)


def test_unknown_parameters_are_one_line_and_the_trainer_is_registered(data, tmp_path):
    result = cli_train(data, tmp_path / "bad", "--param", "bogus=1")
    assert result.exit_code == 2 and result.output.strip().count("\n") == 0
    assert "unknown semantic-movable training parameter(s) ['bogus']" in result.output
    assert trainers()["semantic-movable"] == "mos4d_bench.baselines.semantic_train:train"


def test_the_default_network_is_lmnets_and_widths_salsanext_trains_the_release_network(data, trained, tmp_path):
    out, card = trained
    lmnet_widths = semantic_train.DEFAULTS["widths"]
    assert card["network"]["name"] == f"RangeNet {lmnet_widths}"
    from mos4d_bench.baselines.lmnet.train import DEFAULTS as LMNET_DEFAULTS

    assert lmnet_widths == LMNET_DEFAULTS["widths"]  # the same backbone as the lmnet baseline's
    method = make_method(f"semantic-movable:weights={out / 'best.pt'}")
    assert method.params()["network"] == f"RangeNet {lmnet_widths}"
    assert set(method.model.model.state_dict()) == set(torch.load(out / "best.pt", weights_only=True)["state_dict"])

    big = tmp_path / "salsanext"
    result = cli_train(data, big, "--epochs", "1", "--param", "widths=salsanext", "--param", "point_eval=false")
    assert result.exit_code == 0, result.output
    state = torch.load(big / "best.pt", weights_only=True)["state_dict"]
    assert state["logits.weight"].shape == (st.N_CLASSES, 32, 1, 1)
    assert json.loads((big / "best.json").read_text())["network"]["name"] == "SalsaNext"
    assert "network" not in make_method(f"semantic-movable:weights={big / 'best.pt'}").params()  # as before

    bad = cli_train(data, tmp_path / "bad", "--param", "widths=16-17")
    assert bad.exit_code == 2 and "widths: '16-17'" in bad.output and bad.output.strip().count("\n") == 0


def test_a_plateau_ends_the_run_once_the_validation_curve_is_flat(data, tmp_path):
    from mos4d_bench.training.warmstart import has_plateaued

    out = tmp_path / "run"
    result = cli_train(data, out, "--epochs", "40", "--param", "plateau=0.5", "--param", "min_epochs=2",
                       "--param", "point_eval=false")
    assert result.exit_code == 0, result.output
    card = json.loads((out / "best.json").read_text())
    scores = [float(r["val_miou"]) for r in csv_rows(out / "curves.csv")]
    assert len(scores) == card["epochs_run"]
    # it stopped at the first epoch the rule calls flat, or ran all 40
    flat_at = next((n for n in range(1, len(scores) + 1) if has_plateaued(scores[:n], 0.5, 2)), None)
    assert card["plateaued"] == (flat_at is not None) and card["finished"]
    assert card["epochs_run"] == (flat_at if flat_at is not None else 40)


def csv_rows(path):
    import csv

    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_learning_map_is_semantic_kittis():
    assert set(st.LEARNING_MAP) == set(LABEL_NAMES)  # every raw id SemanticKITTI defines, no other
    table = st.learning_table()
    assert table.dtype == np.int8 and [int(table[i]) for i in (252, 253, 254, 257, 258, 60, 13, 0, 1, 99, 251)] == \
        [1, 7, 6, 5, 4, 9, 5, -1, -1, -1, -1]
    assert all(table[raw] == c for c, raw in st.LEARNING_MAP_INV.items() if c)  # inv and map agree
    assert len(st.CLASS_NAMES) == len(st.LEARNING_MAP_INV) == 20


def test_class_weights_miou_and_loss_on_hand_made_arrays():
    counts = np.zeros(20, np.int64)
    counts[[1, 9]] = [300, 100]
    w = st.class_weights(counts, epsilon=0.001)
    expected = np.zeros(20)
    expected[1], expected[9] = 1 / np.sqrt(0.75 + 0.001), 1 / np.sqrt(0.25 + 0.001)
    np.testing.assert_allclose(w, expected, rtol=1e-6)

    truth = np.array([1, 1, 1, 1, 9, 9, 9, 9, 9, 9, 13, 13, -1, -1])
    pred = np.array([1, 1, 1, 9, 9, 9, 9, 9, 1, 1, 0, 0, 1, 13])  # predictions on ignored (-1) never count
    conf = st.confusion_matrix(pred, truth)
    assert conf.sum() == 12 and conf[1, 1] == 3 and conf[9, 1] == 2 and conf[13, 0] == 2
    result = st.class_iou(conf)
    # car: 3 / (4 + 5 - 3); road: 4 / (6 + 5 - 4); building: 0 / 2 (predicted unlabeled: a miss)
    assert result["iou"]["car"] == 0.5 and result["iou"]["road"] == 4 / 7 and result["iou"]["building"] == 0.0
    assert result["miou"] == pytest.approx((0.5 + 4 / 7 + 0.0) / 3, abs=1e-15)
    assert len(result["absent"]) == 16 and "person" in result["absent"] and "car" not in result["absent"]

    probs = torch.tensor([[0.5, 0.25, 0.25], [0.1, 0.8, 0.1], [0.2, 0.2, 0.6]]).T.reshape(1, 3, 1, 3)
    labels = torch.tensor([[[1, 2, -1]]])
    weight = torch.tensor([0.0, 2.0, 1.0])
    want = (2.0 * -np.log(0.25) + 1.0 * -np.log(0.1)) / 3.0  # the ignored pixel counts nowhere
    assert float(st.weighted_nll(probs, labels, weight)) == pytest.approx(want, rel=1e-6)
    none = st.weighted_nll(probs.requires_grad_(), torch.full((1, 1, 3), -1), weight)
    assert float(none.detach()) == 0.0 and none.requires_grad


def test_ship_makes_a_release_folder_that_loads_back_within_float16(trained, tmp_path, capsys):
    out, card = trained
    dest = tmp_path / "weights" / "salsanext_semantic_toy"
    record = ship(out, dest, half=True)
    for name in ("SalsaNext_valid_best", "arch_cfg.yaml", "data_cfg.yaml", "model_card.md", "model_card.json",
                 "curves.csv"):
        assert (dest / name).is_file(), name
    shipped = torch.load(dest / "SalsaNext_valid_best", weights_only=True)
    assert shipped["state_dict"]["head.weight"].dtype == torch.float16  # the default: lmnet's small network
    assert record["sha256"] == file_sha256(dest / "SalsaNext_valid_best") and record["dtype"] == "float16"
    shipped_card = json.loads((dest / "model_card.json").read_text())
    assert shipped_card["shipped"] == record and shipped_card["steps"] == card["steps"]
    original = torch.load(out / "best.pt", weights_only=True)["state_dict"]
    loaded = SemanticSalsaNext(dest).model.state_dict()
    for key, value in original.items():
        if value.is_floating_point():
            assert loaded[key].dtype == torch.float32
            torch.testing.assert_close(loaded[key], value.half().float(), rtol=0, atol=0)
        else:
            assert torch.equal(loaded[key], value)
    assert make_method(f"semantic-movable:weights={dest}").params()["weights_sha256"] == record["sha256"]

    exact = tmp_path / "exact"
    assert ship_main([str(out), str(exact)]) == 0 and "as trained" in capsys.readouterr().out
    assert file_sha256(exact / "SalsaNext_valid_best") == file_sha256(out / "best.pt")
    (tmp_path / "a-file").write_text("x")
    assert ship_main([str(out), str(tmp_path / "a-file")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "ships as a folder" in err


def test_a_shipped_model_folder_is_what_the_models_file_finds(trained, tmp_path):
    from mos4d_bench.baselines.lmnet.method import WEIGHTS_DIR as LMNET_WEIGHTS_DIR
    from mos4d_bench.baselines.semantic_movable import WEIGHTS_DIR
    from mos4d_bench.suites import load_suite
    from mos4d_bench.suites.identity import folder_sha256
    from mos4d_bench.suites.models import _shipped_path, model_status
    from mos4d_bench.suites.schema import parse_model

    out, _ = trained
    folder = tmp_path / "salsanext_semantic_toy"
    ship(out, folder, half=True)
    section = {"method": "semantic-movable", "data": "d", "train": ["00"], "val": ["01"],
               "out": str(tmp_path / "never-trained"), "shipped": str(folder)}
    status = model_status(parse_model("toy", section))
    assert status.source == "shipped" and status.weights == folder
    assert status.record()["sha256"] == folder_sha256(folder)
    (folder / "SalsaNext_valid_best").unlink()
    for name in ("arch_cfg.yaml", "data_cfg.yaml", "model_card.md", "model_card.json", "curves.csv", "curves.png"):
        (folder / name).unlink(missing_ok=True)
    assert model_status(parse_model("toy", section)).source == "missing"  # an empty folder is no model

    suite = load_suite(Path(__file__).resolve().parents[2] / "suites" / "synthetic-benchmark-v2.toml")
    entry = suite.train["semantic-urban"]
    assert _shipped_path(entry) == WEIGHTS_DIR / "semantic_urban"
    assert WEIGHTS_DIR == LMNET_WEIGHTS_DIR  # baselines/weights/, beside lmnet's models
    assert (entry.method, entry.data, entry.format, entry.train, entry.val, entry.seed) == \
        ("semantic-movable", "default", "synthetic", ["00", "01", "02", "03"], ["08"], 0)
    assert entry.out == "runs/train/semantic-urban-small"
    # The entry is what made the shipped model: its card (written by the trainer) ran these params.
    import json

    card = json.loads((WEIGHTS_DIR / "semantic_urban" / "model_card.json").read_text())
    for sitting in card["sittings"]:  # every sitting ran the entry's params (a sitting's budget aside)
        ran = sitting["params"]
        assert all(ran[k] == v for k, v in entry.params.items() if k != "budget_s"), (entry.params, ran)
    assert card["epochs"] == entry.epochs and card["finished"]
    assert set(entry.params) <= set(semantic_train.DEFAULTS)


@pytest.mark.cuda
def test_training_on_cuda_writes_weights_the_cpu_loads(data, tmp_path):
    out = tmp_path / "run"
    result = cli_train(data, out, "--param", "device=cuda")
    assert result.exit_code == 0, result.output
    method = make_method(f"semantic-movable:weights={out / 'best.pt'}")
    assert next(method.model.model.parameters()).device.type == "cpu"
