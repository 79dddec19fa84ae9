"""lmnet's warm start (``init``) and stopping rule (``plateau``); 4DMOS's step decay (``lr_drop``)."""

import json

import pytest
import torch
from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.methods.mos4d.train import learning_rate
from mos4d_bench.testing import write_toy_sequence
from mos4d_bench.training.warmstart import has_plateaued

TINY = ["H=8", "W=64", "fov_up=20", "fov_down=-45", "n_residuals=1", "widths=4-4", "crop=32", "batch=2",
        "save_every=1", "point_eval=false"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("warm")
    write_toy_sequence(root, "00", n_scans=6, n_points=600, seed=0, box_speed=15.0)
    write_toy_sequence(root, "01", n_scans=4, n_points=600, seed=1, box_speed=15.0)
    return root


def train(root, out, *params, epochs=2, resume=False):
    args = ["train", "lmnet", "--data", str(root), "--train", "00", "--val", "01", "--out", str(out), "--seed", "1",
            "--epochs", str(epochs)] + (["--resume"] if resume else [])
    for p in [*TINY, *params]:
        args += ["--param", p]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    return json.loads((out / "best.json").read_text()) if (out / "best.json").is_file() else None


def learned(state):
    return {k: v for k, v in state.items() if "running" not in k and "num_batches" not in k}


def test_init_starts_from_the_given_weights_and_keeps_their_normalisation(data, tmp_path):
    train(data, tmp_path / "src", epochs=1)
    src = torch.load(tmp_path / "src" / "best.pt", weights_only=True)
    # lr 0: training cannot move the weights, so they stay the init's (batch-norm statistics follow the data).
    card = train(data, tmp_path / "ft", f"init={tmp_path / 'src' / 'best.pt'}", "lr=0", "weight_decay=0", epochs=1)
    got = torch.load(tmp_path / "ft" / "best.pt", weights_only=True)
    want = learned(src["state_dict"])
    assert want and all(torch.equal(got["state_dict"][k], v) for k, v in want.items())
    assert got["norm"] == src["norm"]
    assert len(card["init"]["sha256"]) == 64 and card["sittings"][0]["params"]["init"] == card["init"]
    fresh = train(data, tmp_path / "fresh", "lr=0", "weight_decay=0", epochs=1)
    assert fresh["init"] is None
    got = torch.load(tmp_path / "fresh" / "best.pt", weights_only=True)["state_dict"]
    assert not all(torch.equal(got[k], v) for k, v in want.items())
    bad = CliRunner().invoke(app, ["train", "lmnet", "--data", str(data), "--train", "00", "--val", "01",
                                   "--out", str(tmp_path / "bad"), "--epochs", "1", "--param", "widths=8-8",
                                   "--param", f"init={tmp_path / 'src' / 'best.pt'}",
                                   *[a for p in TINY if not p.startswith("widths") for a in ("--param", p)]])
    assert bad.exit_code == 2 and "init" in bad.output and "widths" in bad.output  # one line, no traceback


def test_a_flat_validation_curve_ends_the_run_and_resume_keeps_it_finished(data, tmp_path):
    # lr 0: the validation IoU cannot change, so the curve is flat as soon as min_epochs have run.
    card = train(data, tmp_path, "lr=0", "weight_decay=0", "plateau=0.5", "min_epochs=3", epochs=20)
    assert card["stopped"] == "validation curve flat" and card["epochs"] == 3 and card["steps"] == 9  # 3 batches
    again = train(data, tmp_path, "lr=0", "weight_decay=0", "plateau=0.5", "min_epochs=3", epochs=20, resume=True)
    assert again["steps"] == 9 and torch.load(tmp_path / "last.pt", weights_only=True)["global_step"] == 9


def test_plateau_rule_and_step_decay():
    assert not has_plateaued([0.1, 0.2, 0.3, 0.4, 0.5], 0.2, 3)  # still rising
    assert has_plateaued([0.1, 0.5, 0.4, 0.45, 0.3], 0.2, 3)  # the last fifth did not beat 0.5
    assert not has_plateaued([0.5, 0.4], 0.5, 3) and not has_plateaued([0.5, 0.4, 0.3], None, 3)
    p = {"lr": 1e-3, "lr_drop": 2}
    assert [learning_rate(p, e) for e in range(4)] == pytest.approx([1e-3, 1e-3, 1e-4, 1e-4])
    assert learning_rate({"lr": 1e-3, "lr_drop": None}, 9) == 1e-3


def test_lmnet_step_decay_lowers_the_rate_from_the_given_epoch(data, tmp_path):
    train(data, tmp_path, "lr=0.001", "lr_drop=1", epochs=2)
    state = torch.load(tmp_path / "last.pt", weights_only=True)
    assert state["optimizer"]["param_groups"][0]["lr"] == pytest.approx(1e-4)
