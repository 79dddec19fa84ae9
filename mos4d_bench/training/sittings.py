"""The epoch loop of a resumable range-image trainer: batches, ``budget_s`` stops, validation, best and last.

The lmnet and semantic SalsaNext trainers share it: both draw batches of cached range images in
an order fixed by ``(seed, epoch)``, augment with a generator fixed by ``(seed, epoch, batch)``
(so a resumed epoch continues exactly where an interrupted one stopped), save ``last.pt`` every
``save_every`` steps and when the sitting's time is up, validate after each epoch and keep the
best weights. What differs is given as functions: the step (loss of one batch), the validation
(its score, loss and what to record) and the best bundle.

Not imported by :mod:`mos4d_bench.training` on purpose: the 4DMOS method imports that package,
so its cells' code fingerprints stay as they are when this loop changes.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mos4d_bench.progress import track
from mos4d_bench.training.card import History
from mos4d_bench.training.checkpoints import Checkpointer
from mos4d_bench.training.curves import CurveLog


@dataclass
class Validation:
    """One epoch's validation: ``score`` decides the best weights (higher is better)."""

    score: float
    loss: float
    history: dict[str, Any] = field(default_factory=dict)  # fields of the sitting's history record
    curves: dict[str, Any] = field(default_factory=dict)  # columns of curves.csv
    extra: Any = None  # handed to ``save_best``


@dataclass
class Progress:
    """Where a run stands, as ``last.pt`` stores it (``best_key`` names the best score there)."""

    epoch: int = 0
    step_in_epoch: int = 0
    global_step: int = 0
    best: float = -1.0
    best_epoch: int = -1
    elapsed_s: float = 0.0
    flat: bool = False  # the run ended because its validation curve flattened

    @classmethod
    def of(cls, state: dict[str, Any] | None, best_key: str) -> Progress:
        if not state:
            return cls()
        return cls(state["epoch"], state["step_in_epoch"], state["global_step"], state[best_key],
                   state["best_epoch"], state["elapsed_s"])


def run_epochs(*, name: str, score_name: str, epochs: int, n_items: int, batch: int, seed: int,
               budget_s: float | None, save_every: int, model: Any, optimizer: Any, ckpt: Checkpointer,
               history: History, curves: CurveLog, progress: Progress, best_key: str,
               step: Callable[[np.ndarray, np.random.Generator], float], validate: Callable[[], Validation],
               save_best: Callable[[int, Validation], None],
               last_state: Callable[[], dict[str, Any]] = dict,
               flat: Callable[[], bool] | None = None,
               lr_at: Callable[[int], float] | None = None) -> tuple[Progress, float]:
    """Train until ``epochs`` are done or the sitting's ``budget_s`` is spent.

    Args:
        step: the loss of one batch (it does the backward and the optimiser step) given the
            indices of its items in ``range(n_items)`` and the batch's augmentation generator.
        validate: the epoch's :class:`Validation`.
        save_best: called as ``save_best(epoch, validation)`` when the score is the best so far.
        last_state: further entries of ``last.pt`` (read at save time).
        flat: True once the validation curve has flattened (checked after each epoch and before the
            first, so a resumed run that had flattened stays finished); the run then ends, with
            ``progress.flat`` set.
        lr_at: the learning rate of the epoch after so many finished ones (a schedule), set at
            the start of every epoch; None keeps the optimiser's.

    Returns:
        The progress at the end of the sitting and the run's wall time so far (all sittings).
    """
    p = progress
    n_batches = n_items // batch or 1
    started = time.monotonic() - p.elapsed_s
    sitting_started = time.monotonic()
    sitting_ends = time.monotonic() + float(budget_s) if budget_s else float("inf")

    def save_last(step_in_epoch: int) -> None:
        ckpt.save_last(model, optimizer, epoch=p.epoch, step_in_epoch=step_in_epoch, global_step=p.global_step,
                       **{best_key: p.best}, best_epoch=p.best_epoch, **last_state(),
                       elapsed_s=time.monotonic() - started, history=history.records())

    model.train()
    p.flat = bool(flat and p.epoch and flat())
    while p.epoch < epochs and not p.flat:
        order = np.random.default_rng([seed, p.epoch]).permutation(n_items)
        if lr_at is not None:
            for group in optimizer.param_groups:
                group["lr"] = lr_at(p.epoch)
        losses, stopped = [], None
        for b in track(range(p.step_in_epoch, n_batches), description=f"{name} epoch {p.epoch + 1}/{epochs}"):
            losses.append(step(order[b * batch:(b + 1) * batch], np.random.default_rng([seed, p.epoch, b])))
            p.global_step += 1
            out_of_time = time.monotonic() > sitting_ends
            if p.global_step % save_every == 0 or out_of_time:
                history.update(p.global_step, time.monotonic() - sitting_started, epoch=p.epoch)
                save_last(b + 1)
            if out_of_time and b + 1 < n_batches:
                stopped = b + 1
                break
        if stopped is not None:
            print(f"budget_s reached in epoch {p.epoch + 1} at batch {stopped}/{n_batches}; continue with --resume",
                  flush=True)
            break
        val = validate()
        p.epoch, p.step_in_epoch = p.epoch + 1, 0
        history.update(p.global_step, time.monotonic() - sitting_started, epoch=p.epoch, **val.history)
        if val.score > p.best:
            p.best, p.best_epoch = val.score, p.epoch
            save_best(p.epoch, val)
        curves.log(epoch=p.epoch, step=p.global_step, train_loss=float(np.mean(losses)) if losses else float("nan"),
                   val_loss=val.loss, **val.curves, elapsed_s=time.monotonic() - started)
        print(f"epoch {p.epoch}: train loss {curves.rows[-1]['train_loss']:.4f} val loss {val.loss:.4f} "
              f"{score_name} {val.score:.4f} best {p.best:.4f}", flush=True)
        save_last(0)
        p.flat = bool(flat and flat())
        if p.flat:
            print(f"epoch {p.epoch}: the validation curve is flat; the run is finished", flush=True)
        if time.monotonic() > sitting_ends:
            break
    curves.plot()
    return p, time.monotonic() - started
