"""The one epoch loop every trainer uses (``training.sittings``), on a tiny regression it trains in milliseconds:
a run killed or stopped by its budget and resumed ends exactly as an uninterrupted one, the plateau rule ends
a run for good, subsets, schedules, best and last checkpoints and curves are as planned."""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from mos4d_bench.seeding import seed_everything
from mos4d_bench.training import TrainConfig
from mos4d_bench.training.sittings import Hooks, Plan, Run, Validation, run_epochs

pytestmark = pytest.mark.usefixtures("one_thread")
DATA = np.random.default_rng(0).normal(size=(24, 3)).astype(np.float32)
TARGET = DATA @ np.array([1.0, -2.0, 0.5], np.float32)
PLAN = Plan(name="toy", score_name="1/(1+mse)", epochs=3, n_items=len(DATA), batch=4, seed=5, save_every=2,
            lr_at=lambda epoch: 0.05 * 0.5 ** epoch)


class Killed(Exception):
    """The session ending in the middle of a step."""


def sitting(out: Path, plan: Plan = PLAN, resume: bool = False, kill_at: int | None = None,
            scores: list[float] | None = None):
    """One sitting of a toy trainer: a dropout MLP (the torch RNG matters), noisy inputs (the batch's generator
    matters); ``kill_at`` raises in that step of the run, ``scores`` replace the validation score per epoch."""
    seed_everything(0, deterministic=True)
    model = torch.nn.Sequential(torch.nn.Linear(3, 8), torch.nn.Dropout(0.2), torch.nn.Linear(8, 1))
    optimizer = torch.optim.Adam(model.parameters(), lr=0.05)
    config = TrainConfig("toy", out, ["a"], ["b"], out, resume=resume)
    run = Run.open(config, model, optimizer, best_key="best_score", sequences=[], params={})
    x_val, y_val = torch.from_numpy(DATA), torch.from_numpy(TARGET)

    def prepare(indices: np.ndarray, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        x = DATA[indices] + rng.normal(0, 0.05, (len(indices), 3)).astype(np.float32)
        return torch.from_numpy(x), torch.from_numpy(TARGET[indices])

    def step(batch: tuple[torch.Tensor, torch.Tensor]) -> float:
        if kill_at is not None and run.progress.global_step + 1 == kill_at:
            raise Killed
        x, y = batch
        loss = torch.nn.functional.mse_loss(model(x)[:, 0], y)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        return loss.item()

    def validate() -> Validation:
        model.eval()
        with torch.no_grad():
            mse = float(torch.nn.functional.mse_loss(model(x_val)[:, 0], y_val))
        model.train()
        score = scores[run.progress.epoch] if scores else 1 / (1 + mse)  # in (0, 1] like an IoU
        return Validation(score, mse, history={"val_score": score}, curves={"val_iou": score})

    def best_bundle(epoch: int, val: Validation) -> dict:
        return {"state_dict": model.state_dict(), "epoch": epoch, "score": val.score}

    hooks = Hooks(prepare, step, validate, best_bundle, last_state=lambda: {"extra": 1})
    return run_epochs(run, plan, hooks), run


def weights(path: Path, key: str = "model") -> dict[str, torch.Tensor]:
    return torch.load(path, weights_only=True)[key]


def assert_same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def curve_rows(out: Path) -> list[dict[str, str]]:
    with open(out / "curves.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("prefetch", [0, 1])
@pytest.mark.parametrize(("per_epoch", "kill_at"), [(None, 12), (12, 6)])
def test_a_killed_run_resumed_ends_as_an_uninterrupted_one(tmp_path, prefetch, per_epoch, kill_at):
    plan = replace(PLAN, prefetch=prefetch, per_epoch=per_epoch)
    straight, _ = sitting(tmp_path / "a", plan)
    steps = straight.progress.global_step
    assert straight.finished and steps == 3 * ((per_epoch or len(DATA)) // 4)
    with pytest.raises(Killed):  # in the second epoch, a step after the last save of last.pt
        sitting(tmp_path / "b", plan, kill_at=kill_at)
    state = torch.load(tmp_path / "b" / "last.pt", weights_only=True)
    assert state["epoch"] == 1 and state["step_in_epoch"] > 0 and state["global_step"] == kill_at - 2
    resumed, run = sitting(tmp_path / "b", plan, resume=True)
    assert resumed.finished and resumed.progress.global_step == steps
    assert_same(weights(tmp_path / "a" / "last.pt"), weights(tmp_path / "b" / "last.pt"))
    assert_same(weights(tmp_path / "a" / "best.pt", "state_dict"), weights(tmp_path / "b" / "best.pt", "state_dict"))
    # the same rows, the resumed epoch's mean training loss included (the wall time aside)
    untimed = [[{k: float(v) for k, v in r.items() if k != "elapsed_s"} for r in curve_rows(tmp_path / d)]
               for d in "ab"]
    assert untimed[0] == untimed[1] and len(untimed[0]) == 3
    assert [s["from_step"] for s in run.history.records()] == [0, kill_at - 2]


def test_a_budget_ends_each_sitting_and_resuming_finishes_the_same_run(tmp_path):
    plan = replace(PLAN, epochs=2, batch=8)
    straight, _ = sitting(tmp_path / "a", plan)
    # a budget spent by the first step: every sitting takes one step, saves last.pt and ends
    plan, sittings = replace(plan, budget_s=1e-9), 0
    done = sitting(tmp_path / "b", plan)[0]
    while not done.finished:
        sittings += 1
        before = done.progress.global_step
        done = sitting(tmp_path / "b", plan, resume=True)[0]
        assert done.progress.global_step == before + 1
    assert sittings + 1 == straight.progress.global_step == 6
    assert_same(weights(tmp_path / "a" / "last.pt"), weights(tmp_path / "b" / "last.pt"))
    state = torch.load(tmp_path / "b" / "last.pt", weights_only=True)
    assert len(state["history"]) == 6 and state["extra"] == 1 and state["best_score"] == straight.progress.best


def test_a_flat_validation_curve_ends_the_run_for_good(tmp_path):
    scores = [0.5, 0.6, 0.55, 0.5, 0.7, 0.8]  # flat after epoch 4: the last half did not beat 0.6
    plan = replace(PLAN, epochs=6, plateau=0.5, min_epochs=3)
    outcome, _ = sitting(tmp_path, plan, scores=scores)
    assert outcome.progress.epoch == outcome.epochs == 4 and outcome.finished
    assert outcome.stopped == "validation curve flat" and outcome.progress.best_epoch == 2
    state = torch.load(tmp_path / "last.pt", weights_only=True)
    assert state["plateaued"] and state["epoch"] == 4
    again, _ = sitting(tmp_path, replace(plan, epochs=10), resume=True, scores=scores)
    assert again.finished and again.progress.global_step == outcome.progress.global_step  # no step more
    assert torch.load(tmp_path / "best.pt", weights_only=True)["epoch"] == 2


def test_schedule_subsets_curves_and_best(tmp_path):
    plan = replace(PLAN, per_epoch=8, loss_column="loss")
    orders = [plan.order(e) for e in range(3)]
    assert all(len(set(o.tolist())) == 8 for o in orders) and len({tuple(sorted(o)) for o in orders}) == 3
    assert np.array_equal(plan.order(1), replace(plan).order(1))  # fixed by (seed, epoch)
    outcome, run = sitting(tmp_path, plan)
    assert run.optimizer.param_groups[0]["lr"] == pytest.approx(0.05 * 0.25)  # the third epoch's rate
    rows = curve_rows(tmp_path)
    assert list(rows[0]) == ["epoch", "step", "loss", "val_loss", "val_iou", "elapsed_s"] and len(rows) == 3
    best = torch.load(tmp_path / "best.pt", weights_only=True)
    assert best["score"] == outcome.progress.best == max(float(r["val_iou"]) for r in rows)
    assert best["epoch"] == outcome.progress.best_epoch
    record = run.history.records()[-1]
    assert record["epoch"] == 3 and record["val_score"] == float(rows[-1]["val_iou"]) and record["to_step"] == 6
