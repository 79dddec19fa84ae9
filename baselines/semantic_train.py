"""``mos4d-bench train semantic-movable``: train a semantic range-image segmenter, resumably, for ``semantic-movable``.

The network (:mod:`mos4d_bench.baselines.semantic_network`, 20 classes, 5 input channels: range,
x, y, z, remission) is by default the small SalsaNext-style one ``lmnet`` trains, at ``lmnet``'s
widths (``widths=salsanext``: the semantic SalsaNext release's, ~6x the cost per scan), on range
images projected as
RangeNet++'s ``laserscan.py`` does (the ``lmnet`` convention of
:mod:`mos4d_bench.baselines.range_image.projection`), the channels normalised with the training set's
mean and std. The run folder is a model folder :mod:`mos4d_bench.baselines.semantic_salsanext`
reads: ``best.pt`` (``{"state_dict", ...}``) beside ``arch_cfg.yaml`` (geometry, normalisation, kNN)
and ``data_cfg.yaml`` (``learning_map_inv``), so ``semantic-movable:weights=OUT/best.pt`` runs it;
``python -m mos4d_bench.training.ship OUT DEST`` makes the release layout (``SalsaNext_valid_best``).

Labels: a scan's raw SemanticKITTI ids go through ``semantic-kitti.yaml``'s ``learning_map`` to the
20 training classes (moving-* ids to their static class); class 0 (unlabeled, outlier,
other-structure, other-object) and empty pixels are ignored (-1 in the cache); the classes, the
cache, the weights, the IoU and the loss are in :mod:`mos4d_bench.baselines.semantic_data`.

Loss: SalsaNext's weighted cross-entropy, ``NLLLoss`` on the log of the network's softmax
(clamped at 1e-8, as its ``trainer.py``), without its Lovasz-softmax term. Class weights:
the inverse square root of each class's share of the labelled training pixels,
``1 / sqrt(f_c + epsilon_w)`` (the SalsaNext paper, Sec. III-C; its ``trainer.py`` computes
``1 / (f_c + epsilon_w)`` from the dataset's ``content``); class 0 and classes with no training
pixel weigh 0. Optimiser: Adam with weight decay (the release: SGD with warm-up for 150 GPU
epochs, out of reach of a CPU budget). Validation: every ``val_stride``-th scan of the validation
sequences, full width; the mean IoU of the 19 classes over pixels (classes absent from the
validation ground truth are left out of the mean and listed), the best epoch's weights kept.
At the end, with ``point_eval``: the point mIoU of :class:`SemanticSalsaNext` (kNN on) and the
moving-point IoU of ``semantic-movable`` (movable classes called moving, against the MOS labels).

Parameters (``--param key=value``): ``dropout`` (0.2, the release's), ``crop`` (512 columns),
``batch`` (4), ``lr`` (1e-3), ``weight_decay`` (1e-4), ``epsilon_w`` (1e-3), ``stride`` (1: every
training scan), ``val_stride`` (4), ``threads`` (1), ``save_every`` (50 steps), ``budget_s`` (stop
this sitting after so many seconds; ``--resume`` continues), ``point_eval`` (true),
``H``/``W``/``fov_up``/``fov_down`` (default: the data's sensor profile), ``device`` (``cpu``),
``widths`` (``16-16-32-64-64``, or ``salsanext``), ``plateau`` (none: a fraction f, the run is finished
once no validation mIoU of the last f of its epochs beat the best before them, after at least
``min_epochs`` (10)), as ``lmnet``'s trainer.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from mos4d_bench.baselines.range_image.data import cache_key, load_batch, normalisation
from mos4d_bench.baselines.range_image.projection import RangeProjection
from mos4d_bench.baselines.range_image.residuals import Normalisation
from mos4d_bench.baselines.semantic_data import (
    CACHE_VERSION,
    CLASS_NAMES,
    EVAL_CLASSES,
    LEARNING_MAP_INV,
    N_CLASSES,
    arch_cfg,
    cache_semantic,
    class_counts,
    class_iou,
    class_weights,
    confusion_matrix,
    data_cfg,
    learning_table,
    pad16,
    weighted_nll,
    write_yaml,
)
from mos4d_bench.baselines.semantic_network import DEFAULT_WIDTHS, build, describe, parse_widths
from mos4d_bench.method import SequenceInfo
from mos4d_bench.progress import track
from mos4d_bench.scoring.confusion import Confusion
from mos4d_bench.seeding import seed_everything
from mos4d_bench.training import TrainConfig, hardware, write_model_card
from mos4d_bench.training.sittings import Hooks, Plan, Run, Validation, run_epochs

DEFAULTS: dict[str, Any] = {
    "dropout": 0.2, "crop": 512, "batch": 4, "lr": 1e-3, "weight_decay": 1e-4, "epsilon_w": 1e-3, "stride": 1,
    "val_stride": 4, "threads": 1, "save_every": 50, "point_eval": True, "budget_s": None, "H": None, "W": None,
    "fov_up": None, "fov_down": None, "device": "cpu", "widths": "-".join(map(str, DEFAULT_WIDTHS)), "plateau": None,
    "min_epochs": 10,
}
DEFAULT_EPOCHS = 10


def options(params: dict[str, Any]) -> dict[str, Any]:
    unknown = set(params) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"unknown semantic-movable training parameter(s) {sorted(unknown)}; known: {sorted(DEFAULTS)}")
    opts = {**DEFAULTS, **params}
    parse_widths(opts["widths"])  # a bad value fails before any work
    return opts


def plain_options(opts: dict[str, Any]) -> dict[str, Any]:
    """The options as JSON-plain values (for the history in the checkpoint)."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in opts.items()}


def sensor_of(seq) -> str | None:
    # as lmnet's trainer (not imported from it: a baseline module sits below the trainers' layer)
    meta = seq.provenance.get("meta") or {}
    return meta.get("sensor") or meta.get("sensor_profile")


@torch.no_grad()
def pixel_validation(model, caches, norm: Normalisation, stride: int, weight: torch.Tensor,
                     device: str = "cpu") -> tuple[dict[str, Any], float]:
    """(class IoU over pixels, mean loss) of every ``stride``-th cached validation scan, full width."""
    model.eval()
    conf, losses = np.zeros((N_CLASSES, N_CLASSES), np.int64), []
    for c, cache in enumerate(caches):
        for i in range(0, len(cache), stride):
            x, y = load_batch(caches, [(c, i)], norm)
            h, w = y.shape[-2:]
            xp, yp = pad16(x, y)
            probs = model(xp.to(device))
            losses.append(float(weighted_nll(probs, yp.to(device), weight)))
            pred = probs[..., :h, :w].argmax(1).cpu().numpy()
            conf += confusion_matrix(pred, y.numpy())
    model.train()
    return {**class_iou(conf), "confusion": conf.tolist()}, float(np.mean(losses)) if losses else float("nan")


def point_validation(weights: Path, config: TrainConfig, device: str = "cpu") -> dict[str, Any]:
    """Point mIoU of the model (kNN on) and ``semantic-movable``'s moving IoU over the validation sequences."""
    from mos4d_bench.baselines.semantic_movable import SemanticMovableMethod, movable_table

    method = SemanticMovableMethod(weights=str(weights), knn=True, device=device)
    moving_of, table = movable_table(method.ids), learning_table()
    conf, moving = np.zeros((N_CLASSES, N_CLASSES), np.int64), Confusion()
    for name in config.val:
        seq = config.open(name)
        method.reset(SequenceInfo(seq.name, len(seq), seq.scan_period, seq.has_poses, sensor_of(seq), seq.provenance))
        for i in track(range(len(seq)), description=f"point mIoU on sequence {name}"):
            scan = seq[i]
            ids = np.asarray(method.semantic({"points": scan.points4(), "scan_index": scan.index}), np.int64) & 0xFFFF
            if scan.semantic is not None:
                conf += confusion_matrix(np.maximum(table[ids], 0), table[np.asarray(scan.semantic, np.int64) & 0xFFFF])
            if scan.labels is not None:
                moving.add(Confusion.of(moving_of[ids] > 0.5, scan.labels))
    return {**class_iou(conf), "moving_iou": moving.iou, "moving_counts": {"tp": moving.tp, "fp": moving.fp,
                                                                            "fn": moving.fn}}


def train(config: TrainConfig) -> dict[str, Any]:
    """Train the semantic segmenter; returns the model card."""
    opts = options(config.params)
    epochs = config.epochs or DEFAULT_EPOCHS
    device = str(opts["device"])
    torch.set_num_threads(int(opts["threads"]))
    seed_everything(config.seed, deterministic=True)
    out = config.out
    out.mkdir(parents=True, exist_ok=True)

    train_seqs = [config.open(s) for s in config.train]
    val_seqs = [config.open(s) for s in config.val]
    sensor = sensor_of(train_seqs[0])
    projection = RangeProjection.for_sensor(sensor, train_seqs[0].provenance.get("meta"), convention="lmnet",
                                            **{k: opts[k] for k in ("H", "W", "fov_up", "fov_down")})
    geometry = {"H": projection.H, "W": projection.W, "fov_up": projection.fov_up, "fov_down": projection.fov_down}

    def cache(seq, stride):
        key = cache_key(seq.provenance["root"], seq.name, seq.provenance["frames"], geometry, stride, "lmnet",
                        CACHE_VERSION)
        return cache_semantic(seq, projection, out / "cache" / f"{seq.name}-semantic-{key}", stride)

    train_caches = [cache(s, int(opts["stride"])) for s in train_seqs]
    val_caches = [cache(s, 1) for s in val_seqs]
    norm = normalisation(train_caches)
    counts = class_counts(train_caches)
    weights = class_weights(counts, float(opts["epsilon_w"]))
    weight = torch.from_numpy(weights).to(device)
    # The model folder's YAML files come first, so that any best.pt, even of an unfinished run, loads.
    write_yaml(out / "arch_cfg.yaml", arch_cfg(geometry, norm, sensor, opts, epochs))
    write_yaml(out / "data_cfg.yaml", data_cfg(config))

    widths = parse_widths(opts["widths"])
    net_config = {**geometry, "nclasses": N_CLASSES, "in_channels": 5, "dropout": float(opts["dropout"]),
                  "convention": "lmnet", "network": describe(widths)}
    model = build(widths, N_CLASSES, 5, float(opts["dropout"])).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=float(opts["lr"]), weight_decay=float(opts["weight_decay"]))
    run = Run.open(config, model, optimizer, best_key="best_miou", sequences=train_seqs + val_seqs,
                   params=plain_options(opts))
    if run.state and run.state.get("geometry") not in (None, geometry):
        raise ValueError(f"{run.ckpt.last} was trained on {run.state['geometry']} range images, this sitting asks "
                         f"for {geometry}; resume with the first sitting's H/W/fov_up/fov_down")
    best_val = run.state.get("best_val") if run.state else None
    items = [(c, i) for c, cache_ in enumerate(train_caches) for i in range(len(cache_))]
    batch = int(opts["batch"])

    def prepare(indices: np.ndarray, rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        x, y = load_batch(train_caches, [items[j] for j in indices], norm, crop=int(opts["crop"]), rng=rng)
        return pad16(x, y)

    def step(xy: tuple[torch.Tensor, torch.Tensor]) -> float:
        x, y = xy
        loss = weighted_nll(model(x.to(device)), y.to(device), weight)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        return loss.item()

    def validate() -> Validation:
        val, val_loss = pixel_validation(model, val_caches, norm, int(opts["val_stride"]), weight, device)
        # NaN: no labelled validation pixel, which must not become the best epoch.
        return Validation(float(np.nan_to_num(val["miou"], nan=0.0)), val_loss,
                          history={"val_miou_pixels": val["miou"]}, curves={"val_miou": val["miou"]}, extra=val)

    def best_bundle(epoch: int, validation: Validation) -> dict[str, Any]:
        nonlocal best_val  # the best epoch's class IoUs, for last.pt and the card
        val = validation.extra
        best_val = {k: val[k] for k in ("miou", "iou", "absent")}
        state_dict = {k: v.cpu() for k, v in model.state_dict().items()}  # loads anywhere
        return {"state_dict": state_dict, "config": net_config, "norm": norm.to_dict(),
                "classes": dict(LEARNING_MAP_INV), "class_weights": [float(w) for w in weights],
                "meta": {"epoch": epoch, "val_miou_pixels": val["miou"], "command": config.command()},
                "history": run.history.records()}

    plan = Plan(name=f"semantic {describe(widths)}", score_name="val mIoU (pixels)", epochs=epochs,
                n_items=len(items), batch=batch, seed=config.seed, budget_s=opts["budget_s"],
                save_every=int(opts["save_every"]), plateau=opts["plateau"], min_epochs=int(opts["min_epochs"]),
                plateau_column="val_miou")
    outcome = run_epochs(run, plan, Hooks(prepare, step, validate, best_bundle,
                                          last_state=lambda: {"best_val": best_val, "geometry": geometry}))
    progress, train_time, history, ckpt = outcome.progress, outcome.elapsed_s, run.history, run.ckpt
    epoch, global_step, best_miou, best_epoch = progress.epoch, progress.global_step, progress.best, progress.best_epoch
    if not outcome.finished:
        return {"finished": False, "epoch": epoch, "global_step": global_step, "val_miou_pixels": best_miou,
                "training_time_s": round(train_time, 1)}
    points = point_validation(ckpt.best, config, device) if opts["point_eval"] else None
    bundle = torch.load(ckpt.best, map_location="cpu", weights_only=True)
    present = [c for c in EVAL_CLASSES if counts[c] > 0]
    card = {
        "method": "semantic-movable", "finished": True, "command": config.command(), "seed": config.seed,
        "sittings": history.records(), "training_time_s_all_sittings": history.total_elapsed_s,
        "data": {"root": str(config.data), "format": config.format, "train": ",".join(config.train),
                 "val": ",".join(config.val), "sensor": sensor, "sim": train_seqs[0].provenance.get("meta")},
        "val_miou_pixels": best_miou, "val_iou_pixels_per_class": (best_val or {}).get("iou"),
        "val_classes_absent": (best_val or {}).get("absent"),
        "val_miou_points_knn": points["miou"] if points else None,
        "val_iou_points_per_class": points["iou"] if points else None,
        "val_moving_iou_points": points["moving_iou"] if points else None,
        "val_moving_counts": points["moving_counts"] if points else None,
        "best_epoch": best_epoch, "epochs": epochs, "epochs_run": epoch,
        "plateaued": bool(progress.flat), "steps": global_step, "training_time_s": round(train_time, 1),
        "hardware": hardware(),
        "network": {"name": describe(widths), "classes": N_CLASSES, "input_channels": 5,
                    "parameters": int(sum(p.numel() for p in model.parameters())), "dropout": float(opts["dropout"])},
        "input": {**geometry, "train_crop_columns": int(opts["crop"]), "convention": "lmnet",
                  "channels": "range, x, y, z, remission"},
        "optimisation": {"loss": "weighted NLL of the softmax (SalsaNext's weighted cross-entropy, no Lovasz)",
                         "class_weights": {CLASS_NAMES[c]: float(weights[c]) for c in range(N_CLASSES)},
                         "train_pixels_per_class": {CLASS_NAMES[c]: int(counts[c]) for c in range(N_CLASSES)},
                         "classes_absent_from_training": [CLASS_NAMES[c] for c in EVAL_CLASSES if c not in present],
                         "epsilon_w": float(opts["epsilon_w"]), "optimizer": "Adam", "lr": opts["lr"],
                         "weight_decay": opts["weight_decay"], "batch": batch,
                         "augmentation": "random azimuth crop (yaw roll) + left-right mirror"},
        "normalisation": norm.to_dict(),
    }
    bundle["meta"].update({"val_miou_points_knn": card["val_miou_points_knn"],
                           "val_moving_iou_points": card["val_moving_iou_points"],
                           "training_time_s": round(train_time, 1)})
    bundle["history"] = history.records()
    ckpt.save_best(bundle)
    write_model_card(out / "best", card, f"semantic {describe(widths)} weights (semantic-movable)")
    return card
