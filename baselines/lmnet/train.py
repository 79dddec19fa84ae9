"""``mos4d-bench train lmnet``: train the range-residual CNN, resumably, and write its model card.

Loss: binary cross-entropy over labelled pixels (the project convention shared with
4DMOS); optimiser: Adam with weight decay 1e-4. LMNet itself trains SalsaNext with SGD,
a warm-up and weighted cross-entropy + Lovasz for 150 epochs on GPUs; that is out of
reach of a CPU budget of minutes, so the learning rate defaults to 1e-3 (the shared
1e-4 converges too slowly in a few hundred steps). Moving pixels are rare (2-6 % in the
synthetic world), so positives are up-weighted like SalsaNext's inverse square-root
class-frequency weights: ``pos_weight=auto`` is sqrt(static / moving) over the training labels.

Parameters (``--param key=value``): ``n_residuals`` (8), ``widths`` ("16-16-32-64-64"),
``dropout`` (0.1), ``crop`` (512 columns), ``batch`` (4), ``lr`` (1e-3), ``weight_decay``
(1e-4), ``pos_weight`` ("auto" or a number), ``stride`` (1: every scan), ``val_stride`` (4), ``threads`` (1),
``save_every`` (50 steps), ``budget_s`` (stop this sitting after so many seconds, resumable),
``init`` (none: a weights file to start from, a path or a shipped file's name such as
``lmnet_urban.pt``; its network and inputs must match, and its normalisation is kept, since the
weights were trained on it), ``plateau`` (none: a fraction f, the run is finished once no validation
IoU of the last f of its epochs beat the best before them, after at least ``min_epochs`` (10)),
``lr_drop`` (none: an epoch count E, from epoch E + 1 on the learning rate is a tenth of ``lr``),
``point_eval`` (true: point IoU with kNN of the best weights at
the end), ``H``/``W``/``fov_up``/``fov_down`` (default: the data's sensor profile), ``convention``
(``lmnet``: the release's projection and residual images, see ``projection.py``; ``v1``: the inputs
the shipped ``lmnet_urban.pt`` was trained on). The convention, N and the residual range limits
are stored with the weights, and the method takes them from there. ``samples_per_epoch`` (all items
unless given) trains each epoch on a new subset. Domain randomisation, each option off unless given
(:mod:`mos4d_bench.baselines.lmnet.randomise`: samples made from the points, not the caches):
``sensors``, ``val_sensors``, ``spacings``, ``remission_gain``, ``remission_offset``, ``range_noise``,
``point_dropout``, ``pose_jitter_deg``, ``pose_jitter_m``; the model card records them in ``randomisation``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from mos4d_bench.baselines.lmnet.method import WEIGHTS_DIR, LMNetMethod, build_network
from mos4d_bench.baselines.lmnet.randomise import STATS_SCANS, DomainInputs, grouped_loss
from mos4d_bench.baselines.range_image.data import cache_key, cache_sequence, load_batch, normalisation
from mos4d_bench.baselines.range_image.network import SALSANEXT_PARAMETERS, parameter_count
from mos4d_bench.baselines.range_image.projection import RangeProjection
from mos4d_bench.baselines.range_image.residuals import Normalisation
from mos4d_bench.datasets.poses import describe
from mos4d_bench.method import SequenceInfo
from mos4d_bench.progress import track
from mos4d_bench.scoring.confusion import Confusion
from mos4d_bench.seeding import seed_everything
from mos4d_bench.training import TrainConfig, hardware, warmstart, write_model_card
from mos4d_bench.training.randomise import KEYS as RANDOMISATION
from mos4d_bench.training.randomise import Randomisation
from mos4d_bench.training.sittings import Hooks, Plan, Run, Validation, run_epochs
from mos4d_bench.weights import load_checkpoint_file, plain

DEFAULTS: dict[str, Any] = {
    "n_residuals": 8, "widths": "16-16-32-64-64", "dropout": 0.1, "crop": 512, "batch": 4, "lr": 1e-3,
    "weight_decay": 1e-4, "pos_weight": "auto", "stride": 1, "val_stride": 4, "threads": 1, "save_every": 50,
    "point_eval": True, "budget_s": None, "H": None, "W": None, "fov_up": None, "fov_down": None,
    "min_range": 2.0, "max_range": 50.0, "convention": "lmnet", "init": None, "plateau": None, "min_epochs": 10,
    "lr_drop": None,
}
DEFAULT_EPOCHS = 10
GEOMETRY = ("H", "W", "fov_up", "fov_down")


def options(params: dict[str, Any]) -> dict[str, Any]:
    # The randomisation keys and samples_per_epoch are not DEFAULTS: a run without them records the options it did
    known = set(DEFAULTS) | set(RANDOMISATION) | {"samples_per_epoch"}
    unknown = set(params) - known
    if unknown:
        raise ValueError(f"unknown lmnet training parameter(s) {sorted(unknown)}; known: {sorted(known)}")
    opts = {**DEFAULTS, **params}
    widths = opts["widths"]
    opts["widths"] = [int(w) for w in (widths.split("-") if isinstance(widths, str) else widths)]
    return opts


def plain_options(opts: dict[str, Any]) -> dict[str, Any]:
    """The options as JSON-plain values (for the history in the checkpoint)."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in opts.items()}


def sensor_of(seq) -> str | None:
    meta = seq.provenance.get("meta") or {}
    return meta.get("sensor") or meta.get("sensor_profile")


def class_weight(caches, setting: Any) -> float:
    """``pos_weight`` as given, or sqrt(static / moving) pixels of the training caches for "auto"."""
    if setting != "auto":
        return float(setting)
    counts = np.zeros(3, np.int64)
    for cache in caches:
        for i in range(len(cache)):
            counts += np.bincount(np.asarray(cache.labels[i]).ravel().astype(np.int64) + 1, minlength=3)[:3]
    return float(np.sqrt(counts[1] / max(counts[2], 1)))


def bce(logits: torch.Tensor, labels: torch.Tensor, pos_weight: float) -> torch.Tensor:
    """Mean binary cross-entropy over pixels labelled static or moving."""
    keep = labels >= 0
    if not keep.any():
        return logits.sum() * 0.0
    return F.binary_cross_entropy_with_logits(logits[:, 0][keep], labels[keep].float(),
                                              pos_weight=torch.tensor(float(pos_weight)))


@torch.no_grad()
def pixel_validation(model, caches, norm, stride: int, pos_weight: float) -> tuple[float, float]:
    """(IoU of moving pixels, mean loss) over every ``stride``-th cached validation scan, full width."""
    model.eval()
    counts, losses = Confusion(), []
    for c, cache in enumerate(caches):
        for i in range(0, len(cache), stride):
            x, y = load_batch(caches, [(c, i)], norm)
            logits = model(x)
            losses.append(float(bce(logits, y, pos_weight)))
            counts.add(Confusion.of((logits[:, 0] > 0).numpy().ravel(), y.numpy().ravel()))
    model.train()
    return counts.iou, float(np.mean(losses)) if losses else float("nan")


def point_validation(bundle: dict[str, Any], config: TrainConfig, stride: int = 1) -> float:
    """IoU of moving points (kNN back-projection) of ``bundle`` over the validation sequences."""
    counts = Confusion()
    for name in config.val:
        seq = config.open(name)
        method = LMNetMethod.from_bundle(bundle, **{k: bundle["config"][k] for k in ("H", "W", "fov_up", "fov_down")})
        method.reset(SequenceInfo(seq.name, len(seq), seq.scan_period, seq.has_poses, sensor_of(seq), seq.provenance))
        for i in track(range(len(seq)), description=f"point IoU on sequence {name}"):
            scan = seq[i]
            out = method.step({"points": scan.points4(), "pose": scan.pose, "timestamp": scan.timestamp,
                               "scan_index": scan.index})
            if i % stride == 0:
                counts.add(Confusion.of(out.scores > 0.5, scan.labels))
    return counts.iou


def warm_start(model: torch.nn.Module, path: Path, net_config: dict[str, Any], load: bool = True) -> Normalisation:
    """The normalisation ``path``'s weights were trained with, after loading them into ``model`` (``load``;
    a resumed run already holds its fine-tuned weights, but trains on with the init's normalisation)."""
    bundle, _ = load_checkpoint_file(path)
    theirs = plain(bundle.get("config") or {})
    differ = sorted(k for k in ("n_residuals", "widths", "convention", "H", "W") if k in theirs
                    and list(np.atleast_1d(theirs[k])) != list(np.atleast_1d(net_config[k])))
    if differ:
        raise ValueError(f"init: {path} was trained with other {', '.join(differ)} than this run "
                         f"({', '.join(f'{k}={theirs[k]}' for k in differ)})")
    if load:
        model.load_state_dict({k: v.float() for k, v in bundle["state_dict"].items()})
    return Normalisation.from_dict(plain(bundle["norm"]))


def train(config: TrainConfig) -> dict[str, Any]:
    """Train lmnet; returns the model card."""
    opts = options(config.params)
    init = warmstart.resolve_init(opts["init"], WEIGHTS_DIR) if opts["init"] else None  # before any work
    epochs = config.epochs or DEFAULT_EPOCHS
    torch.set_num_threads(int(opts["threads"]))
    seed_everything(config.seed, deterministic=True)
    out = config.out
    out.mkdir(parents=True, exist_ok=True)

    dr = Randomisation.of(opts)
    domain = DomainInputs(config, opts, dr) if dr.on else None  # off: the cached path below, unchanged
    if domain is not None:
        train_seqs, val_seqs, projection = domain.train, domain.val, domain.base
    else:
        train_seqs = [config.open(s) for s in config.train]
        val_seqs = [config.open(s) for s in config.val]
        projection = RangeProjection.for_sensor(sensor_of(train_seqs[0]), train_seqs[0].provenance.get("meta"),
                                                convention=opts["convention"], **{k: opts[k] for k in GEOMETRY})
    sensor = sensor_of(train_seqs[0])
    geometry = {k: getattr(projection, k) for k in GEOMETRY}
    n_res, ranges = int(opts["n_residuals"]), (float(opts["min_range"]), float(opts["max_range"]))

    def cache(seq, stride, projection=projection):
        source = seq.provenance.get("pose_source")
        poses = [describe(source)] if isinstance(source, dict) and source.get("source", "file") != "file" else []
        convention = [opts["convention"]] if opts["convention"] != "v1" else []
        key = cache_key(seq.provenance["root"], seq.name, seq.provenance["frames"],
                        {k: getattr(projection, k) for k in GEOMETRY}, n_res, ranges, stride, *poses, *convention)
        return cache_sequence(seq, projection, n_res, out / "cache" / f"{seq.name}-{key}", stride, *ranges)

    if domain is not None:  # training samples are made per step; only validation is cached
        train_caches = []
        val_caches = [cache(s, 1, proj) for s, proj in zip(val_seqs, domain.val_projections)]
        norm, auto_weight = domain.statistics(opts["pos_weight"])
    else:
        train_caches = [cache(s, int(opts["stride"])) for s in train_seqs]
        val_caches = [cache(s, 1) for s in val_seqs]
        norm = normalisation(train_caches)

    net_config = {**geometry, "n_residuals": n_res, "widths": opts["widths"], "dropout": float(opts["dropout"]),
                  "min_range": ranges[0], "max_range": ranges[1], "convention": opts["convention"]}
    model = build_network(net_config)
    if init is not None:  # loaded even with --resume: Run.open restores last.pt over it when there is one
        norm = warm_start(model, init, net_config)
    optimizer = torch.optim.Adam(model.parameters(), lr=float(opts["lr"]), weight_decay=float(opts["weight_decay"]))
    init_record = warmstart.init_record(init, WEIGHTS_DIR)
    run = Run.open(config, model, optimizer, best_key="best_iou", sequences=train_seqs + val_seqs,
                   params=plain_options(opts) | {"init": init_record})
    items = domain.items if domain else [(c, i) for c, cache_ in enumerate(train_caches) for i in range(len(cache_))]
    batch = int(opts["batch"])
    pos_weight = auto_weight if domain else class_weight(train_caches, opts["pos_weight"])

    def prepare(indices: np.ndarray, rng: np.random.Generator) -> Any:
        if domain is not None:
            return domain.batch(indices, norm, int(opts["crop"]), rng)
        return load_batch(train_caches, [items[j] for j in indices], norm, crop=int(opts["crop"]), rng=rng)

    def step(xy: Any) -> float:
        if domain is not None:
            loss = grouped_loss(model, xy, pos_weight, bce)
        else:
            x, y = xy
            loss = bce(model(x), y, pos_weight)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        return loss.item()

    def validate() -> Validation:
        val_iou, val_loss = pixel_validation(model, val_caches, norm, int(opts["val_stride"]), pos_weight)
        return Validation(val_iou, val_loss, history={"val_iou_pixels": val_iou}, curves={"val_iou": val_iou})

    def best_bundle(epoch: int, val: Validation) -> dict[str, Any]:
        return {"state_dict": model.state_dict(), "config": net_config, "norm": norm.to_dict(),
                "meta": {"epoch": epoch, "val_iou_pixels": val.score, "command": config.command()},
                "history": run.history.records()}

    per_epoch = opts.get("samples_per_epoch")
    plan = Plan(name="lmnet", score_name="val IoU (pixels)", epochs=epochs, n_items=len(items), batch=batch,
                per_epoch=min(int(per_epoch), len(items)) if per_epoch else None,
                seed=config.seed, budget_s=opts["budget_s"], save_every=int(opts["save_every"]),
                lr_at=lambda epoch: warmstart.learning_rate(opts["lr"], opts["lr_drop"], epoch),
                plateau=opts["plateau"], min_epochs=int(opts["min_epochs"]), plateau_column="val_iou",
                prefetch=1 if domain else 0)  # a randomised batch is computed from points: one ahead, in a worker
    outcome = run_epochs(run, plan, Hooks(prepare, step, validate, best_bundle))
    progress, train_time, history, ckpt = outcome.progress, outcome.elapsed_s, run.history, run.ckpt
    epoch, global_step, best_iou, best_epoch = progress.epoch, progress.global_step, progress.best, progress.best_epoch
    epochs = outcome.epochs  # the epochs run, when the curve flattened before the asked ones ran out
    if not outcome.finished:
        return {"finished": False, "epoch": epoch, "global_step": global_step, "val_iou_pixels": best_iou,
                "training_time_s": round(train_time, 1)}
    bundle = torch.load(ckpt.best, map_location="cpu", weights_only=True)
    point_iou = point_validation(bundle, config) if opts["point_eval"] else None
    card = {
        "method": "lmnet", "finished": True, "command": config.command(), "seed": config.seed,
        "sittings": history.records(), "training_time_s_all_sittings": history.total_elapsed_s,
        "data": {"root": str(config.data), "format": config.format, "train": ",".join(config.train),
                 "val": ",".join(config.val), "sensor": sensor, "sim": train_seqs[0].provenance.get("meta")},
        "val_iou_points_knn": point_iou, "val_iou_pixels": best_iou, "best_epoch": best_epoch, "epochs": epochs,
        "steps": global_step, "training_time_s": round(train_time, 1), "hardware": hardware(),
        "init": init_record,
        "stopped": outcome.stopped,
        "network": {"widths": "-".join(map(str, opts["widths"])), "parameters": parameter_count(model),
                    "salsanext_parameters": int(SALSANEXT_PARAMETERS), "input_channels": 5 + n_res},
        "input": {**geometry, "train_crop_columns": opts["crop"], "n_residuals": n_res, "valid_range_m": list(ranges),
                  "convention": opts["convention"]},
        "optimisation": {"loss": "binary cross-entropy", "pos_weight": pos_weight, "optimizer": "Adam",
                         "lr": opts["lr"], "weight_decay": opts["weight_decay"], "batch": batch,
                         "augmentation": "random azimuth crop (yaw roll) + left-right mirror"},
        "normalisation": norm.to_dict(),
    }
    if domain is not None:
        scans = f"{min(STATS_SCANS, len(items))} evenly spaced unperturbed training scans"
        card["randomisation"] = domain.record(
            f"normalisation {'of the init' if init is not None else 'of ' + scans}; pos_weight "
            f"{'sqrt(static / moving) pixels of ' + scans if opts['pos_weight'] == 'auto' else 'as given'}")
    bundle["meta"].update({"val_iou_points_knn": point_iou, "training_time_s": round(train_time, 1)})
    bundle["history"] = history.records()
    ckpt.save_best(bundle)
    write_model_card(out / "best", card, "lmnet weights")
    return card
