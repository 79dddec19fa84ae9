"""The epoch loop of every trainer (4DMOS, MapMOS, lmnet, semantic SalsaNext), resumable across sittings.

A trainer keeps its data, its model and its loss and validation, and hands the loop three things:

- a :class:`Run` (:meth:`Run.open`): the model and optimiser, restored from ``last.pt`` with
  ``--resume``, the run's history of sittings (this sitting begun), its curves and where it stands;
- a :class:`Plan`: how the run goes: epochs, items and batches (all items or a new subset each
  epoch), seed, ``budget_s``, ``save_every``, the learning rate per epoch, the plateau rule, names;
- :class:`Hooks`: ``prepare`` (a batch from item indices and the batch's generator: reading,
  augmenting), ``step`` (the loss of a prepared batch, with the backward and optimiser step),
  ``validate`` (a :class:`Validation`: the score that picks ``best.pt``, a loss, what to record),
  ``best_bundle`` (what ``best.pt`` holds) and ``last_state`` (further ``last.pt`` entries).

The loop does the rest, the same for all: each epoch's items in an order fixed by ``(seed,
epoch)`` and each batch's generator fixed by ``(seed, epoch, batch)`` (so a resumed epoch continues
exactly where an interrupted one stopped), batches prepared ahead in a worker when asked, the
learning rate set per epoch, ``last.pt`` every ``save_every`` steps, at each epoch's end and when
the sitting's time is up, validation after each epoch, ``best.pt`` at each better score,
``curves.csv``/``.png``, the history, and the end of a run whose validation curve has flattened
(checked after each epoch and before the first, so a resumed run that had flattened stays finished).

Not imported by :mod:`mos4d_bench.training` on purpose: the 4DMOS method imports that package,
so its cells' code fingerprints stay as they are when this loop changes.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import closing
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mos4d_bench.progress import track
from mos4d_bench.training.card import History, data_record
from mos4d_bench.training.checkpoints import Checkpointer
from mos4d_bench.training.config import TrainConfig
from mos4d_bench.training.curves import CurveLog
from mos4d_bench.training.prefetch import prefetch
from mos4d_bench.training.warmstart import has_plateaued

SUBSET_STREAM = 7  # keeps an epoch's subset draw apart from its shuffle (both are fixed by seed and epoch)


@dataclass
class Validation:
    """One epoch's validation: ``score`` decides the best weights (higher is better)."""

    score: float
    loss: float | None = None  # None: the trainer computes none (no ``val_loss`` column)
    history: dict[str, Any] = field(default_factory=dict)  # fields of the sitting's history record
    curves: dict[str, Any] = field(default_factory=dict)  # columns of curves.csv
    extra: Any = None  # handed to ``best_bundle``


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
    epoch_losses: list[float] = field(default_factory=list)  # the current epoch's, so far (its mean is logged)

    @classmethod
    def of(cls, state: dict[str, Any] | None, best_key: str) -> Progress:
        if not state:
            return cls()
        # 4DMOS' own loop wrote "step" and saved only at epoch ends; its files resume at an epoch's start.
        return cls(state["epoch"], state.get("step_in_epoch", 0), state.get("global_step", state.get("step", 0)),
                   state[best_key], state.get("best_epoch", -1), state["elapsed_s"],
                   epoch_losses=list(state.get("epoch_losses", [])))


@dataclass
class Plan:
    """How a run goes through its ``n_items`` items (what ``Hooks.prepare`` indexes)."""

    name: str  # of the progress bars
    score_name: str  # of ``Validation.score`` in the log lines
    epochs: int
    n_items: int
    batch: int = 1
    per_epoch: int | None = None  # a different subset of so many items each epoch; None: all of them
    seed: int = 0
    budget_s: float | None = None  # this sitting's time; None: no limit
    save_every: int = 50  # steps between saves of last.pt (also saved at epoch ends and budget stops)
    lr_at: Callable[[int], float] | None = None  # the learning rate after so many finished epochs; None: keep
    plateau: float | None = None  # the plateau fraction (warmstart.has_plateaued); None: run all epochs
    min_epochs: int = 10
    plateau_column: str = "val_iou"  # the curves.csv column the plateau rule reads
    loss_column: str = "train_loss"  # the curves.csv column of the epoch's mean training loss
    prefetch: int = 0  # batches prepared ahead in a worker thread (0: in the loop's own thread)

    def order(self, epoch: int) -> np.ndarray:
        """The items of an epoch in the order they are trained on, fixed by ``(seed, epoch)``."""
        if self.per_epoch is None:
            return np.random.default_rng([self.seed, epoch]).permutation(self.n_items)
        subset = np.random.default_rng([self.seed, epoch, SUBSET_STREAM]).permutation(self.n_items)[: self.per_epoch]
        return subset[np.random.default_rng([self.seed, epoch]).permutation(len(subset))]

    def flat(self, rows: list[dict[str, float]]) -> bool:
        if not self.plateau:
            return False
        return has_plateaued([r[self.plateau_column] for r in rows], self.plateau, self.min_epochs)


@dataclass
class Hooks:
    """What is a trainer's own: its data, its loss, its validation and its weights."""

    prepare: Callable[[np.ndarray, np.random.Generator], Any]  # item indices, the batch's generator -> batch
    step: Callable[[Any], float]  # the loss of a prepared batch, after its backward and optimiser step
    validate: Callable[[], Validation]
    best_bundle: Callable[[int, Validation], dict[str, Any]]  # (epoch, validation) -> best.pt's content
    last_state: Callable[[], dict[str, Any]] = dict  # further entries of last.pt (read at save time)


@dataclass
class Run:
    """A run as this sitting holds it: model, optimiser, checkpoints, history, curves and progress."""

    model: Any
    optimizer: Any
    ckpt: Checkpointer
    history: History
    curves: CurveLog
    progress: Progress
    best_key: str  # the name of the best score in last.pt ("best_iou", "best_miou")
    state: dict[str, Any] | None = None  # the rest of the last.pt it resumed from; None for a fresh run

    @classmethod
    def open(cls, config: TrainConfig, model: Any, optimizer: Any, *, best_key: str, sequences: list[Any],
             params: dict[str, Any]) -> Run:
        """Restore ``last.pt`` (with ``--resume``) and begin this sitting in the history."""
        ckpt = Checkpointer(config.out)
        state = ckpt.load_last(model, optimizer) if config.resume else None
        progress, history = Progress.of(state, best_key), History.of(state)
        history.begin(config.command(), data_record(config, sequences), progress.global_step, params)
        return cls(model, optimizer, ckpt, history, CurveLog(config.out, resume=state is not None), progress,
                   best_key, state)

    def save_last(self, step_in_epoch: int, elapsed_s: float, extra: dict[str, Any]) -> None:
        p = self.progress
        self.ckpt.save_last(self.model, self.optimizer, epoch=p.epoch, step_in_epoch=step_in_epoch,
                            global_step=p.global_step, **{self.best_key: p.best}, best_epoch=p.best_epoch,
                            plateaued=p.flat, epoch_losses=list(p.epoch_losses), **extra, elapsed_s=elapsed_s,
                            history=self.history.records())


@dataclass
class Outcome:
    """How a sitting left the run."""

    progress: Progress
    elapsed_s: float  # the run's wall time, all sittings
    epochs: int  # the run's length: the plan's epochs, or those run when the curve flattened first

    @property
    def finished(self) -> bool:
        return self.progress.epoch >= self.epochs

    @property
    def stopped(self) -> str | None:
        return "validation curve flat" if self.progress.flat else None


class _Clock:
    """The run's wall time over all sittings, and this sitting's time and budget."""

    def __init__(self, elapsed_s: float, budget_s: float | None) -> None:
        now = time.monotonic()
        self.run_started, self.sitting_started = now - elapsed_s, now
        self.ends = now + float(budget_s) if budget_s else float("inf")

    def run_s(self) -> float:
        return time.monotonic() - self.run_started

    def sitting_s(self) -> float:
        return time.monotonic() - self.sitting_started

    def out_of_time(self) -> bool:
        return time.monotonic() > self.ends


def run_epochs(run: Run, plan: Plan, hooks: Hooks) -> Outcome:
    """Train until the plan's epochs are done, the validation curve is flat or ``budget_s`` is spent."""
    p, clock = run.progress, _Clock(run.progress.elapsed_s, plan.budget_s)
    run.model.train()
    p.flat = bool(p.epoch and plan.flat(run.curves.rows))
    while p.epoch < plan.epochs and not p.flat:
        if not _train_epoch(run, plan, hooks, clock):
            break
        _end_epoch(run, plan, hooks, clock)
        if clock.out_of_time():
            break
    elapsed_s = clock.run_s()  # not the plot: last.pt, where the next sitting starts its clock, leaves it out
    run.curves.plot()
    return Outcome(p, elapsed_s, p.epoch if p.flat else plan.epochs)


def _train_epoch(run: Run, plan: Plan, hooks: Hooks, clock: _Clock) -> bool:
    """The epoch's remaining steps; False when the sitting's time ran out before its end."""
    p = run.progress
    if plan.lr_at is not None:  # the schedule follows the epoch, so a resumed run keeps it
        for group in run.optimizer.param_groups:
            group["lr"] = plan.lr_at(p.epoch)
    order = plan.order(p.epoch)
    n_batches = len(order) // plan.batch or 1
    first = p.step_in_epoch
    jobs = [(order[b * plan.batch:(b + 1) * plan.batch], np.random.default_rng([plan.seed, p.epoch, b]))
            for b in range(first, n_batches)]
    with closing(prefetch(lambda job: hooks.prepare(*job), jobs, depth=plan.prefetch)) as batches:
        bar = track(batches, total=len(jobs), description=f"{plan.name} epoch {p.epoch + 1}/{plan.epochs}")
        for b, batch in enumerate(bar, start=first):
            p.epoch_losses.append(hooks.step(batch))
            p.global_step += 1
            out_of_time = clock.out_of_time()
            if p.global_step % plan.save_every == 0 or out_of_time:
                run.history.update(p.global_step, clock.sitting_s(), epoch=p.epoch)
                run.save_last(b + 1, clock.run_s(), hooks.last_state())
            if out_of_time and b + 1 < n_batches:
                print(f"budget_s reached in epoch {p.epoch + 1} at batch {b + 1}/{n_batches}; continue with --resume",
                      flush=True)
                return False
    return True


def _end_epoch(run: Run, plan: Plan, hooks: Hooks, clock: _Clock) -> None:
    """Validate, keep the best weights, log the curves and the history, check the plateau, save last.pt."""
    p = run.progress
    val = hooks.validate()
    losses, p.epoch_losses = p.epoch_losses, []
    p.epoch, p.step_in_epoch = p.epoch + 1, 0
    run.history.update(p.global_step, clock.sitting_s(), epoch=p.epoch, **val.history)
    if val.score > p.best:
        p.best, p.best_epoch = val.score, p.epoch
        run.ckpt.save_best(hooks.best_bundle(p.epoch, val))
    train_loss = float(np.mean(losses)) if losses else float("nan")
    val_loss = {} if val.loss is None else {"val_loss": val.loss}
    run.curves.log(epoch=p.epoch, step=p.global_step, **{plan.loss_column: train_loss}, **val_loss, **val.curves,
                   elapsed_s=clock.run_s())
    shown = "".join(f" val loss {v:.4f}" for v in val_loss.values())
    print(f"epoch {p.epoch}: train loss {train_loss:.4f}{shown} {plan.score_name} {val.score:.4f} best {p.best:.4f}",
          flush=True)
    p.flat = plan.flat(run.curves.rows)  # before saving, so that last.pt says so
    run.save_last(0, clock.run_s(), hooks.last_state())
    if p.flat:
        print(f"epoch {p.epoch}: the validation curve is flat; the run is finished", flush=True)
