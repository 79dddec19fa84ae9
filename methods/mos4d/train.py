"""Training 4DMOS: binary cross-entropy over all points of all N scans of a window.

``mos4d-bench train mos4d --data ROOT --train 00,01 --val 08 --out DIR [--resume] [--param k=v ...]``

Adam (lr 1e-4, weight decay 1e-4) as in the paper; the whole 4D cloud is augmented with
one random rotation about z, shift, flip, scale and per-point jitter. Windows are cropped
to ``max_range`` (50 m, as 4DMOS). Validation runs the network on fixed windows of the
validation sequences and scores the current (newest) scan of each: the online IoU_MOS;
``best.pt`` keeps the best one. ``budget_s`` ends a sitting cleanly after that many
seconds (``last.pt`` holds everything; ``--resume`` continues), since CPU runs here span
several sessions. The epochs, budget, checkpoints, schedule and plateau rule are the shared loop's
(:mod:`mos4d_bench.training.sittings`): each epoch trains on ``samples_per_epoch`` windows drawn
anew from ``(seed, epoch)``, each window augmented by a generator of ``(seed, epoch, step)``, so a
sitting stopped mid-epoch resumes exactly where it stopped; windows are read one ahead of the step.

Parameters (``--param``): n_scans 10, dt 0.1, voxel_size 0.1, max_range 50, planes
(8 comma-free widths as ``8-16-32-64-64-32-16-8``), init_dim 8, lr 1e-4, weight_decay 1e-4,
samples_per_epoch 200, val_windows 24, budget_s none, threads none, pos_weight 1 (weight of
moving points in the loss; 1 is the paper's plain BCE, larger values counter the imbalance
of short runs), init none (a weights file to start from instead of random weights: fine-tuning,
e.g. a window variant or another domain started from ``mos4d_urban.pt``; the architecture must
match), poses true (``false`` stacks past scans without their poses: the paper's ablation [D]),
loss_scans ``all`` (the paper: every scan of the window is supervised) or ``current`` (only the
newest scan: the single-output ablation [E]; such weights default to ``strategy=online``),
priors ``0.25-0.35-0.5-0.65`` (after each sitting, p0 is chosen among these by the final IoU_MOS
of ``best.pt`` through the harness on the first ``prior_scans`` (200) scans of each validation
sequence, 0-50 m; ``none`` skips it and the paper's 0.25 applies), plateau none (a fraction f:
the run is finished once no validation IoU of the last f of its epochs beat the best before them,
after at least min_epochs 10: the curve has flattened), lr_drop none (an epoch count E: from epoch
E + 1 on the learning rate is a tenth of ``lr``, a step decay in one sitting; a resumed run keeps
the schedule, since it follows the epoch), save_every 20 (steps between saves of ``last.pt``,
which is also saved at each epoch's end and when ``budget_s`` is up). Domain randomisation, each
option off unless given (:mod:`mos4d_bench.methods.mos4d.randomise`): ``sensors``, ``val_sensors``,
``spacings``, ``range_noise``, ``point_dropout``, ``pose_jitter_deg``, ``pose_jitter_m``; the model card
records them in ``randomisation``.

``best.pt`` and ``last.pt`` carry the run's history: every sitting's exact command, data, steps
and wall time, from which the model card is written. ``best.pt`` carries ``settings``: what the
model was trained and validated with (n_scans, dt, voxel_size, max_range, poses, strategy,
prior); ``mos4d`` takes them as its defaults.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mos4d_bench.method import parse_value
from mos4d_bench.methods.mos4d.loader import ScanCache, augment, window_sample
from mos4d_bench.methods.mos4d.method import moving_logit
from mos4d_bench.methods.mos4d.network import MinkUNet14, forward_points, load_checkpoint
from mos4d_bench.methods.mos4d.randomise import DomainWindows, randomisation
from mos4d_bench.scoring.confusion import Confusion
from mos4d_bench.seeding import seed_everything
from mos4d_bench.training import Checkpointer, TrainConfig, hardware, warmstart, write_model_card
from mos4d_bench.training.sittings import Hooks, Plan, Run, Validation, run_epochs

DEFAULTS: dict[str, Any] = {
    "n_scans": 10, "dt": 0.1, "voxel_size": 0.1, "max_range": 50.0, "planes": "8-16-32-64-64-32-16-8", "init_dim": 8,
    "lr": 1e-4, "weight_decay": 1e-4, "samples_per_epoch": 200, "val_windows": 24, "budget_s": None, "threads": None,
    "pos_weight": 1.0, "init": None, "poses": True, "loss_scans": "all", "priors": "0.25-0.35-0.5-0.65",
    "prior_scans": 200, "plateau": None, "min_epochs": 10, "lr_drop": None, "save_every": 20,
}


def as_bool(value: Any) -> bool:
    """A boolean parameter; text (a ``TrainConfig`` built by hand) goes through the CLI's own parser."""
    if isinstance(value, str):
        parsed = parse_value(value)
        if not isinstance(parsed, bool) and parsed not in (0, 1):
            raise ValueError(f"expected true or false, got {value!r}")
        return bool(parsed)
    return bool(value)


def build_model(p: dict[str, Any]) -> MinkUNet14:
    planes = tuple(int(v) for v in str(p["planes"]).split("-"))
    return MinkUNet14(in_channels=1, out_channels=3, planes=planes, init_dim=int(p["init_dim"]))


def train(config: TrainConfig) -> dict[str, Any]:
    p = {**DEFAULTS, **config.params}
    p["poses"] = as_bool(p["poses"])
    if p["loss_scans"] not in ("all", "current"):
        raise ValueError(f"loss_scans must be 'all' or 'current', got {p['loss_scans']!r}")
    if p["threads"]:
        torch.set_num_threads(int(p["threads"]))
    seed_everything(config.seed, deterministic=True)
    out = config.out
    out.mkdir(parents=True, exist_ok=True)
    dr = randomisation(config.params, p["poses"])
    domain = DomainWindows(config, p, dr) if dr.on else None  # off: the plain path below, unchanged
    if domain is not None:
        train_seqs, val_seqs, train_ends, val_ends = domain.train, domain.val, domain.train_ends, domain.val_ends
    else:
        open_ = config.open
        train_seqs, val_seqs = [open_(s) for s in config.train], [open_(s) for s in config.val]
        skip = max(1, round(p["dt"] / train_seqs[0].scan_period))
        first = (int(p["n_scans"]) - 1) * skip
        train_ends = [(k, i) for k, seq in enumerate(train_seqs) for i in range(first, len(seq))]
        val_rng = np.random.default_rng(12345)
        val_ends = [(k, i) for k, seq in enumerate(val_seqs) for i in range(first, len(seq))]
        chosen = val_rng.choice(len(val_ends), min(int(p["val_windows"]), len(val_ends)), replace=False)
        val_ends = [val_ends[j] for j in sorted(chosen)]

    model = build_model(p)
    optimizer = torch.optim.Adam(model.parameters(), lr=float(p["lr"]), weight_decay=float(p["weight_decay"]))
    init = resolve_init(p["init"]) if p["init"] else None
    run = Run.open(config, model, optimizer, best_key="best_iou", sequences=train_seqs + val_seqs,
                   params={k: v for k, v in p.items() if k != "init"} | {"init": init_record(init)})
    if init is not None and run.state is None:  # a resumed run already holds its (fine-tuned) weights
        load_checkpoint(model, init)
    bundle_config = {k: p[k] for k in ("n_scans", "dt", "voxel_size", "max_range", "init_dim", "poses", "loss_scans")}
    bundle_config |= {"planes": [int(v) for v in str(p["planes"]).split("-")]}
    settings = {"n_scans": int(p["n_scans"]), "dt": float(p["dt"]), "voxel_size": float(p["voxel_size"]),
                "max_range": float(p["max_range"]), "poses": p["poses"],
                "strategy": "online" if p["loss_scans"] == "current" else "bayes"}
    scans = ScanCache()  # every scan is read and cropped once, for training and validation windows

    def window(seq, end):
        if domain is not None:
            return domain.window(seq, end, scans)
        return window_sample(seq, end, int(p["n_scans"]), skip, float(p["max_range"]), p["poses"], scans)

    def prepare(indices: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Reading, stacking, augmenting one window: runs in the loop's worker, one window ahead of the step."""
        if domain is not None:  # its spacing and perturbations first, from the same generator
            points, labels = domain.sample(int(indices[0]), rng, scans)
        else:
            k, end = train_ends[int(indices[0])]
            points, labels = window(train_seqs[k], end)
        if p["loss_scans"] == "current":  # [E]: only the newest scan is supervised
            labels = np.where(points[:, 3] == 0, labels, -1)
        return augment(points, rng), labels

    def step(sample: tuple[np.ndarray, np.ndarray]) -> float:
        points, labels = sample
        target = torch.from_numpy(labels.astype(np.float32))
        logit = moving_logit(forward_points(model, torch.from_numpy(points), float(p["voxel_size"])))
        mask = torch.from_numpy(labels >= 0)
        loss = torch.nn.functional.binary_cross_entropy_with_logits(
            logit[mask], target[mask], pos_weight=torch.tensor(float(p["pos_weight"])))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        return float(loss.detach())

    def validation() -> Validation:
        val_iou = validate(model, val_seqs, val_ends, window, p)
        return Validation(val_iou, history={"val_iou": val_iou}, curves={"val_iou": val_iou})

    def best_bundle(epoch: int, val: Validation) -> dict[str, Any]:
        return {"state_dict": model.state_dict(), "config": bundle_config, "settings": settings,
                "val_iou": val.score, "epoch": epoch, "step": run.progress.global_step,
                "history": run.history.records()}

    epochs = config.epochs or 20
    plan = Plan(name="mos4d", score_name="val IoU (online)", epochs=epochs, n_items=len(train_ends),
                per_epoch=int(p["samples_per_epoch"]), seed=config.seed, budget_s=p["budget_s"],
                save_every=int(p["save_every"]), lr_at=lambda epoch: learning_rate(p, epoch), plateau=p["plateau"],
                min_epochs=int(p["min_epochs"]), plateau_column="val_iou", loss_column="loss", prefetch=1)
    # "step": the name 4DMOS' last.pt has always given the step count (beside the loop's global_step)
    outcome = run_epochs(run, plan, Hooks(prepare, step, validation, best_bundle,
                                          last_state=lambda: {"step": run.progress.global_step}))
    epoch, best = outcome.progress.epoch, outcome.progress.best
    n = int(p["prior_scans"])
    prior_seqs = [config.open(name, frames=(seq.frames[0], seq.frames[min(len(seq), n) - 1] + 1))
                  for name, seq in zip(config.val, val_seqs)]
    selection = select_prior(run.ckpt.best, prior_seqs, p) if run.ckpt.best.is_file() else None
    card = {"method": "mos4d", "command": config.command(), "data": str(config.data), "train": config.train,
            "val": config.val, "seed": config.seed, "epochs_done": epoch, "steps": outcome.progress.global_step,
            "val_iou_online": best, "training_time_s": round(outcome.elapsed_s, 1), "params": bundle_config,
            "hardware": hardware(), "pos_weight": float(p["pos_weight"]), "init": init_record(init),
            "settings": {**settings, **({"prior": selection["prior"]} if selection else {})},
            "prior_selection": selection, "finished": outcome.finished,
            # flat before the asked epochs ran out (a curve that flattens at the last epoch ran them all)
            "stopped": outcome.stopped if outcome.epochs < epochs else None,
            "validation_curve": [{k: r.get(k) for k in ("epoch", "step", "val_iou")} for r in run.curves.rows],
            "sittings": run.history.records()}
    if domain is not None:
        card["randomisation"] = domain.record()
    write_model_card(out / "best", card, "4DMOS (mos4d) weights")
    return card


def learning_rate(p: dict[str, Any], epoch: int) -> float:
    """The learning rate of the epoch after ``epoch`` finished ones (``lr``, ``lr_drop``)."""
    return warmstart.learning_rate(p["lr"], p.get("lr_drop"), epoch)


@torch.no_grad()
def validate(model: MinkUNet14, seqs, ends, window, p: dict[str, Any]) -> float:
    """Online IoU_MOS over the newest scan of each validation window."""
    model.eval()
    counts = Confusion()
    for k, end in ends:
        points, labels = window(seqs[k], end)
        logit = moving_logit(forward_points(model, torch.from_numpy(points), float(p["voxel_size"]))).numpy()
        current = points[:, 3] == 0
        counts.add(Confusion.of(logit[current] > 0, labels[current]))
    model.train()
    return counts.iou


def select_prior(best: Path, val_seqs, p: dict[str, Any]) -> dict[str, Any] | None:
    """Choose p0 for ``best`` on the validation sequences and store it in its ``settings``.

    Each prior of ``p["priors"]`` runs the method through the harness (network outputs cached,
    so only the fusion repeats); the highest final IoU_MOS over all validation scans wins.
    """
    if p["priors"] in (None, "none", ""):
        return None
    from mos4d_bench.methods.mos4d.method import Mos4dMethod
    from mos4d_bench.runner import run

    priors = [float(v) for v in str(p["priors"]).split("-")]
    cache = best.parent / "prior-cache"
    counts = {prior: Confusion() for prior in priors}
    for seq in val_seqs:
        for prior in priors:
            summary = run(Mos4dMethod(weights=str(best), prior=prior, cache=str(cache), scan_period=seq.scan_period),
                          seq, max_range=50.0)
            counts[prior].add(Confusion(summary["tp"], summary["fp"], summary["fn"]))
    shutil.rmtree(cache, ignore_errors=True)  # per-scan logits of every window: large, and only needed here
    ious = {prior: c.iou for prior, c in counts.items()}
    chosen = max(priors, key=lambda prior: (ious[prior], -priors.index(prior)))
    bundle = torch.load(best, map_location="cpu", weights_only=True)
    bundle["settings"] = {**bundle.get("settings", {}), "prior": chosen}
    Checkpointer(best.parent).save_best(bundle)
    return {"prior": chosen, "final_iou_by_prior": {str(k): v for k, v in ious.items()},
            "sequences": [s.name for s in val_seqs], "scans": [len(s) for s in val_seqs],
            "evaluation_range_m": [0.0, 50.0]}


def resolve_init(init: str | Path) -> Path:
    """The weights file named by ``init``: a path, or a file name in the shipped weights folder."""
    from mos4d_bench.methods.mos4d.method import WEIGHTS_DIR

    return warmstart.resolve_init(init, WEIGHTS_DIR)


def init_record(path: Path | None) -> dict[str, str] | None:
    """Which weights a fine-tuned model started from (path and sha256), for its model card."""
    from mos4d_bench.methods.mos4d.method import WEIGHTS_DIR

    return warmstart.init_record(path, WEIGHTS_DIR)
