"""Shared training utilities and ``mos4d-bench train``: resume is exact, curves and cards are written; lmnet's
warm start (``init``) and stopping rule (``plateau``), the trainers' step decay (``lr_drop``)."""

import json

import numpy as np
import pandas as pd
import pytest
import torch
from typer.testing import CliRunner

import mos4d_bench.baselines.lmnet.train as lmnet_train
from mos4d_bench.cli import app
from mos4d_bench.methods.mos4d.train import learning_rate
from mos4d_bench.scoring.confusion import Confusion
from mos4d_bench.testing import write_toy_sequence
from mos4d_bench.training import Checkpointer, CurveLog, TrainConfig, trainer, trainers
from mos4d_bench.training.warmstart import has_plateaued

TINY = ["H=8", "W=64", "fov_up=20", "fov_down=-45", "n_residuals=1", "widths=4-4", "crop=32", "batch=2",
        "save_every=1", "point_eval=false"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("train")
    write_toy_sequence(root, "00", n_scans=6, n_points=600, seed=0, box_speed=15.0)
    write_toy_sequence(root, "01", n_scans=4, n_points=600, seed=1, box_speed=15.0)
    return root


def cli_train(root, out, *extra):
    args = ["train", "lmnet", "--data", str(root), "--train", "00", "--val", "01", "--out", str(out), "--seed", "3"]
    for p in TINY:
        args += ["--param", p]
    return CliRunner().invoke(app, args + list(extra))


def test_resume_after_a_kill_mid_epoch_matches_an_uninterrupted_run(data, tmp_path, monkeypatch):
    straight = cli_train(data, tmp_path / "a", "--epochs", "2")
    assert straight.exit_code == 0, straight.output
    real, calls = lmnet_train.load_batch, {"n": 0}

    def dying(*args, **kwargs):
        if kwargs.get("rng") is not None:
            calls["n"] += 1
            if calls["n"] == 5:  # epoch 2, second batch: the session ends here
                raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(lmnet_train, "load_batch", dying)
    killed = cli_train(data, tmp_path / "b", "--epochs", "2")
    assert killed.exit_code != 0 and (tmp_path / "b" / "last.pt").is_file()
    monkeypatch.setattr(lmnet_train, "load_batch", real)
    resumed = cli_train(data, tmp_path / "b", "--epochs", "2", "--resume")
    assert resumed.exit_code == 0, resumed.output
    a = torch.load(tmp_path / "a" / "last.pt", weights_only=True)["model"]
    b = torch.load(tmp_path / "b" / "last.pt", weights_only=True)["model"]
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0)
    rows_a = (tmp_path / "a" / "curves.csv").read_text().splitlines()
    rows_b = (tmp_path / "b" / "curves.csv").read_text().splitlines()
    assert len(rows_a) == len(rows_b) == 3
    card = (tmp_path / "a" / "best.json").read_text()
    assert "training_time_s" in card and "--seed 3" in card


def test_unknown_trainer_and_parameters(data, tmp_path):
    assert cli_train(data, tmp_path, "--param", "bogus=1").exit_code != 0
    result = CliRunner().invoke(app, ["train", "nope", "--data", str(data), "--out", str(tmp_path)])
    assert result.exit_code != 0 and "lmnet" in result.output
    assert "lmnet" in trainers() and callable(trainer("lmnet"))


def test_checkpointer_curves_and_config(tmp_path):
    model = torch.nn.Linear(2, 1)
    opt = torch.optim.Adam(model.parameters())
    ckpt = Checkpointer(tmp_path)
    assert ckpt.load_last(model, opt) is None
    torch.manual_seed(5)
    ckpt.save_last(model, opt, epoch=3)
    expected = torch.rand(1)
    state = ckpt.load_last(model, opt)
    assert state["epoch"] == 3 and torch.rand(1) == expected  # RNG state restored
    log = CurveLog(tmp_path)
    log.log(epoch=1, loss=0.5)
    log.log(epoch=2, loss=0.25)
    log.plot()
    assert CurveLog(tmp_path, resume=True).rows[-1] == {"epoch": 2.0, "loss": 0.25}
    assert (tmp_path / "curves.png").is_file()
    config = TrainConfig("lmnet", tmp_path, ["00"], ["08"], tmp_path / "out", params={"lr": 0.001})
    assert config.command().endswith("--seed 0 --param lr=0.001")
    counts = Confusion.of(np.array([1, 1, 0, 0], bool), np.array([1, 0, 1, -1]))
    assert (counts.tp, counts.fp, counts.fn) == (1, 1, 1) and counts.iou == pytest.approx(1 / 3)


def test_budget_ends_a_sitting_and_resume_finishes(data, tmp_path):
    first = cli_train(data, tmp_path, "--epochs", "1", "--param", "budget_s=0.0001")
    assert first.exit_code == 0 and '"finished": false' in first.output
    assert not (tmp_path / "best.json").exists()
    second = cli_train(data, tmp_path, "--epochs", "1", "--resume")
    assert second.exit_code == 0 and (tmp_path / "best.json").is_file()
    assert torch.load(tmp_path / "last.pt", weights_only=True)["global_step"] == 3  # 6 scans, batch 2


def test_resume_state_loads_weights_only_also_from_files_with_numpy_rng_states(tmp_path):
    from mos4d_bench.seeding import rng_state

    model = torch.nn.Linear(2, 1)
    optimizer = torch.optim.Adam(model.parameters())
    ckpt = Checkpointer(tmp_path)
    ckpt.save_last(model, optimizer, epoch=3)
    np.random.seed(7)
    want = np.random.random(3)
    np.random.seed(7)
    old_style = {"model": model.state_dict(), "optimizer": optimizer.state_dict(), "epoch": 4,
                 "rng": {**rng_state(), "numpy": np.random.get_state()}}  # how last.pt stored it before
    (tmp_path / "old").mkdir()
    torch.save(old_style, tmp_path / "old" / "last.pt")
    assert ckpt.load_last(model, optimizer)["epoch"] == 3
    assert Checkpointer(tmp_path / "old").load_last(model, optimizer)["epoch"] == 4
    np.testing.assert_array_equal(np.random.random(3), want)  # the old file's NumPy state was restored


def train(root, out, *params, epochs=2, resume=False):
    """The card of an lmnet run with these extra ``--param``s (None when it did not finish)."""
    extra = [a for p in params for a in ("--param", p)] + (["--resume"] if resume else [])
    result = cli_train(root, out, "--epochs", str(epochs), *extra)
    assert result.exit_code == 0, result.output
    return json.loads((out / "best.json").read_text()) if (out / "best.json").is_file() else None


def learned(state):
    return {k: v for k, v in state.items() if "running" not in k and "num_batches" not in k}


def test_init_starts_from_the_given_weights_and_keeps_their_normalisation(data, tmp_path):
    train(data, tmp_path / "src", epochs=1)
    src = torch.load(tmp_path / "src" / "best.pt", weights_only=True)
    # lr 0: training cannot move the weights, so they stay the init's (batch-norm statistics follow the data).
    # --resume on a folder without last.pt is a fresh run: it starts from the init too
    card = train(data, tmp_path / "ft", f"init={tmp_path / 'src' / 'best.pt'}", "lr=0", "weight_decay=0", epochs=1,
                 resume=True)
    got = torch.load(tmp_path / "ft" / "best.pt", weights_only=True)
    want = learned(src["state_dict"])
    assert want and all(torch.equal(got["state_dict"][k], v) for k, v in want.items())
    assert got["norm"] == src["norm"]
    assert len(card["init"]["sha256"]) == 64 and card["sittings"][0]["params"]["init"] == card["init"]
    fresh = train(data, tmp_path / "fresh", "lr=0", "weight_decay=0", epochs=1)
    assert fresh["init"] is None
    got = torch.load(tmp_path / "fresh" / "best.pt", weights_only=True)["state_dict"]
    assert not all(torch.equal(got[k], v) for k, v in want.items())
    bad = cli_train(data, tmp_path / "bad", "--epochs", "1", "--param", "widths=8-8",  # the later value wins
                    "--param", f"init={tmp_path / 'src' / 'best.pt'}")
    assert bad.exit_code == 2 and "init" in bad.output and "widths" in bad.output  # one line, no traceback


def test_a_resumed_warm_start_trains_on_with_the_inits_normalisation(data, tmp_path):
    train(data, tmp_path / "src", epochs=1)
    bundle = torch.load(tmp_path / "src" / "best.pt", weights_only=True)
    bundle["norm"]["mean"] = [m + 1.0 for m in bundle["norm"]["mean"]]  # not the training data's own
    torch.save(bundle, tmp_path / "init.pt")
    train(data, tmp_path / "ft", f"init={tmp_path / 'init.pt'}", epochs=1)
    card = train(data, tmp_path / "ft", f"init={tmp_path / 'init.pt'}", epochs=2, resume=True)
    for key in ("mean", "std"):  # float32 in the run
        assert card["normalisation"][key] == pytest.approx(bundle["norm"][key], rel=1e-6)


def test_a_flat_validation_curve_ends_the_run_and_resume_keeps_it_finished(data, tmp_path):
    # lr 0: only batch-norm statistics move, so the validation IoU soon stops improving.
    card = train(data, tmp_path, "lr=0", "weight_decay=0", "plateau=0.5", "min_epochs=3", epochs=20)
    scores = pd.read_csv(tmp_path / "curves.csv")["val_iou"].tolist()
    assert card["stopped"] == "validation curve flat" and card["epochs"] == len(scores) < 20
    assert has_plateaued(scores, 0.5, 3) and not has_plateaued(scores[:-1], 0.5, 3)  # the first flat epoch
    assert card["steps"] == 3 * len(scores)  # 6 scans, batch 2
    again = train(data, tmp_path, "lr=0", "weight_decay=0", "plateau=0.5", "min_epochs=3", epochs=20, resume=True)
    assert again["steps"] == card["steps"] == torch.load(tmp_path / "last.pt", weights_only=True)["global_step"]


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
