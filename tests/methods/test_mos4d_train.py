"""The 4DMOS trainer on toy sequences: it learns, resumes, is deterministic, fine-tunes and has the ablation options."""

import json

import numpy as np
import pytest
import torch

from mos4d_bench.methods.mos4d.method import WEIGHTS_DIR
from mos4d_bench.methods.mos4d.train import init_record, resolve_init, window_sample
from mos4d_bench.testing import write_toy_sequence
from mos4d_bench.training import TrainConfig, trainer

# A small network and window, so that a step costs milliseconds.
TINY = {"n_scans": 3, "dt": 0.1, "voxel_size": 0.5, "max_range": 30, "planes": "4-4-8-8-8-8-4-4", "init_dim": 4,
        "lr": 1e-2, "samples_per_epoch": 4, "val_windows": 3, "threads": 1}


@pytest.fixture(scope="module")
def toy_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("mos4d_train")
    write_toy_sequence(root, "00", n_scans=8, n_points=1500, seed=0, box_speed=12.0)
    write_toy_sequence(root, "01", n_scans=8, n_points=1500, seed=1, box_speed=0.0)
    write_toy_sequence(root, "02", n_scans=8, n_points=1500, seed=2, box_speed=12.0)
    return root


def run(root, out, epochs=2, resume=False, **params):
    config = TrainConfig("mos4d", root, ["00", "01"], ["02"], out, seed=0, epochs=epochs, resume=resume,
                         params={**TINY, **params})
    return trainer("mos4d")(config)


def weights(out):
    return torch.load(out / "best.pt", weights_only=True)["state_dict"]


def test_training_writes_weights_card_and_curves(toy_root, tmp_path):
    card = run(toy_root, tmp_path / "a")
    assert card["finished"] and card["steps"] == 8 and card["epochs_done"] == 2
    assert 0.0 <= card["val_iou_online"] <= 1.0
    saved = json.loads((tmp_path / "a" / "best.json").read_text())
    assert saved["command"].startswith("mos4d-bench train mos4d") and saved["params"]["n_scans"] == 3
    rows = (tmp_path / "a" / "curves.csv").read_text().splitlines()
    assert rows[0] == "epoch,step,loss,val_iou,elapsed_s" and len(rows) == 3
    # best.pt carries the settings it was trained with and the prior chosen on validation,
    # and the method takes them as its defaults.
    bundle = torch.load(tmp_path / "a" / "best.pt", weights_only=True)
    selection = card["prior_selection"]
    assert selection["prior"] in (0.25, 0.35, 0.5, 0.65) and len(selection["final_iou_by_prior"]) == 4
    best = max(selection["final_iou_by_prior"].values())
    assert selection["final_iou_by_prior"][str(selection["prior"])] == best
    assert bundle["settings"] == {"n_scans": 3, "dt": 0.1, "voxel_size": 0.5, "max_range": 30.0, "poses": True,
                                  "strategy": "bayes", "prior": selection["prior"]} == card["settings"]
    from mos4d_bench.methods.mos4d.method import Mos4dMethod

    method = Mos4dMethod(weights=str(tmp_path / "a" / "best.pt"))
    assert (method.n_scans, method.voxel_size, method.max_range, method.prior) == (3, 0.5, 30.0, selection["prior"])
    assert method.param_sources()["prior"] == "weights"


def test_same_seed_same_weights_and_resume_continues(toy_root, tmp_path):
    run(toy_root, tmp_path / "a", epochs=2)
    run(toy_root, tmp_path / "b", epochs=2)
    a, b = weights(tmp_path / "a"), weights(tmp_path / "b")
    assert all(torch.equal(a[k], b[k]) for k in a)
    card = run(toy_root, tmp_path / "b", epochs=3, resume=True)
    assert card["steps"] == 12 and card["epochs_done"] == 3
    assert len((tmp_path / "b" / "curves.csv").read_text().splitlines()) == 4


def test_init_starts_from_given_weights(toy_root, tmp_path, monkeypatch):
    run(toy_root, tmp_path / "src", epochs=1)
    src = tmp_path / "src" / "best.pt"
    # lr 0: fine-tuning cannot move the weights, so they must be the init's exactly (batch-norm
    # running statistics still follow the data, so they are left out).
    card = run(toy_root, tmp_path / "ft", epochs=1, init=str(src), lr=0.0, weight_decay=0.0)
    # The card names the init so that another machine can use it: no absolute path of this one.
    assert card["init"]["path"] == str(src.resolve()) and len(card["init"]["sha256"]) == 64  # outside cwd
    monkeypatch.chdir(tmp_path)
    assert init_record(src)["path"] == "src/best.pt"
    shipped = WEIGHTS_DIR / "mos4d_urban_long" / "mos4d_urban_long.pt"
    assert init_record(shipped)["path"] == "mos4d_urban_long.pt"
    assert resolve_init("mos4d_urban_long.pt") == resolve_init("mos4d_urban_long") == shipped.resolve()
    got, want = weights(tmp_path / "ft"), weights(tmp_path / "src")
    learned = [k for k in want if "running" not in k and "num_batches" not in k]
    assert learned and all(torch.equal(got[k], want[k]) for k in learned)
    run(toy_root, tmp_path / "fresh", epochs=1, lr=0.0, weight_decay=0.0)  # no init: random weights
    fresh = weights(tmp_path / "fresh")
    assert not all(torch.equal(fresh[k], want[k]) for k in learned)
    with pytest.raises(FileNotFoundError, match="init"):
        run(toy_root, tmp_path / "bad", epochs=1, init=str(tmp_path / "none.pt"))


def test_ablation_options(toy_root, tmp_path):
    from mos4d_bench.datasets import open_sequence

    seq = open_sequence(toy_root, "00")
    with_poses, labels = window_sample(seq, 4, 3, 1, 30.0)
    without, labels_without = window_sample(seq, 4, 3, 1, 30.0, poses=False)
    current = with_poses[:, 3] == 0
    assert np.array_equal(with_poses[current], without[current]) and np.array_equal(labels, labels_without)
    assert not np.allclose(with_poses[~current, :3], without[~current, :3])  # the ego moves in the toy world
    card = run(toy_root, tmp_path / "e", epochs=1, loss_scans="current", poses="false", priors="none")
    assert card["params"]["loss_scans"] == "current" and card["params"]["poses"] is False
    assert card["settings"]["strategy"] == "online" and card["settings"]["poses"] is False  # [E] and [D] defaults
    assert "prior" not in card["settings"] and card["prior_selection"] is None
    with pytest.raises(ValueError, match="loss_scans"):
        run(toy_root, tmp_path / "x", epochs=1, loss_scans="oldest")
