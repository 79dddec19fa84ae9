"""``mos4d-bench train mapmos``: MapMOS' network on scans and local maps, resumably, with its model card.

``mos4d-bench train mapmos --data ROOT --train 00,01 --val 08 --out DIR [--resume] [--param k=v ...]``

As MapMOS' ``TrainingModule``: binary cross-entropy over every point of the scan and of the map (map
labels from a voxel map of ground truth, ``samples.py``), Adam (lr 1e-4, weight decay 1e-4) with the
learning rate times 0.99 per epoch (``StepLR``), MapMOS' augmentation, samples whose scan has under
0.1 % moving points skipped. Validation scores the scan points of every ``val_stride``-th validation
scan (MapMOS' ``val_moving_iou_scan``, which picks its checkpoint); ``best.pt`` keeps the best.

Samples are replayed once per sequence and cached under ``OUT/cache``. Each epoch goes over
``samples_per_epoch`` samples drawn from the training scans (every ``stride``-th one), ``batch`` per
step. Parameters (``--param``): voxel_size 0.1, delay 10, max_range 50 (samples and the method's range),
map_voxel_size 0.5, map_points_per_voxel 20, map_min_range 3, map_max_range 100, belief_voxel_size 0.25,
belief_range 150 (stored for the method), map true (false: the scan-only variant), planes
``8-16-32-64-64-32-16-8``, init_dim 8, lr 1e-4, lr_decay 0.99, weight_decay 1e-4, pos_weight 1, batch 1,
samples_per_epoch 100, stride 1, val_stride 4, threads 1, save_every 20, budget_s none, plateau none,
min_epochs 10, init none (weights to start from: a path, or a shipped model's name; its network widths
and voxel size must be this run's; a resumed run continues from its own last.pt), eval_scans 100 (the method
through the harness on that many scans of each validation sequence with ``best.pt`` at the end,
online and final IoU on the card; 0 skips it).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from mos4d_bench.method import parse_value
from mos4d_bench.methods.mapmos import samples as S
from mos4d_bench.methods.mapmos.network import build_network, forward_points, index_features
from mos4d_bench.methods.mapmos.settings import read_weights, weights_bundle
from mos4d_bench.scoring.confusion import Confusion
from mos4d_bench.seeding import seed_everything
from mos4d_bench.training import TrainConfig, hardware, warmstart, write_model_card
from mos4d_bench.training.sittings import Hooks, Plan, Run, Validation, run_epochs

DEFAULTS: dict[str, Any] = {
    "voxel_size": 0.1, "delay": 10, "max_range": 50.0, "map_voxel_size": 0.5, "map_points_per_voxel": 20,
    "map_min_range": 3.0, "map_max_range": 100.0, "belief_voxel_size": 0.25, "belief_range": 150.0, "map": True,
    "planes": "8-16-32-64-64-32-16-8", "init_dim": 8, "lr": 1e-4, "lr_decay": 0.99, "weight_decay": 1e-4,
    "pos_weight": 1.0, "batch": 1, "samples_per_epoch": 100, "stride": 1, "val_stride": 4, "threads": 1,
    "save_every": 20, "budget_s": None, "plateau": None, "min_epochs": 10, "init": None, "eval_scans": 100,
}
DEFAULT_EPOCHS = 20
SETTINGS = ("voxel_size", "delay", "max_range", "map_voxel_size", "map_points_per_voxel", "map_min_range",
            "map_max_range", "belief_voxel_size", "belief_range", "map")


def options(params: dict[str, Any]) -> dict[str, Any]:
    unknown = set(params) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"unknown mapmos training parameter(s) {sorted(unknown)}; known: {sorted(DEFAULTS)}")
    p = {**DEFAULTS, **params}
    flag = parse_value(p["map"]) if isinstance(p["map"], str) else p["map"]
    if flag not in (True, False, 0, 1):
        raise ValueError(f"map must be true or false, got {p['map']!r}")
    p["map"] = bool(flag)
    p["planes"] = [int(v) for v in str(p["planes"]).split("-")]
    if len(p["planes"]) != 8:
        raise ValueError(f"planes needs 8 widths separated by '-', got {params.get('planes')!r}")
    return p


def warm_start(model, path: Path, p: dict[str, Any]) -> None:
    """Start from ``path``'s network (read as data); its widths and voxel size must be the run's."""
    start = read_weights(path)
    if list(start.planes) != list(p["planes"]) or start.init_dim != int(p["init_dim"]):
        raise ValueError(f"init: {path} has network widths {list(start.planes)} (init_dim {start.init_dim}), this run "
                         f"{p['planes']} (init_dim {p['init_dim']})")
    stored = start.settings.get("voxel_size")
    if stored is not None and abs(float(stored) - float(p["voxel_size"])) > 1e-9:
        raise ValueError(f"init: {path} was trained at voxel_size {stored}, this run uses {p['voxel_size']}")
    model.load_state_dict(start.state_dict)


def network_input(sample: dict[str, np.ndarray], use_map: bool) -> dict[str, np.ndarray]:
    return sample if use_map else {**sample, "map": sample["map"][:0], "map_age": sample["map_age"][:0],
                                   "map_labels": sample["map_labels"][:0]}


def batch_tensors(parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> tuple[torch.Tensor, ...]:
    """``(P, 5)`` ``[batch, x, y, z, t]``, the features (each sample's indices normalised on their own), labels."""
    coords, feats, labels = [], [], []
    for b, (xyzt, indices, lab) in enumerate(parts):
        coords.append(torch.cat([torch.full((len(xyzt), 1), float(b)), torch.from_numpy(xyzt)], dim=1))
        feats.append(index_features(torch.from_numpy(indices)))
        labels.append(torch.from_numpy(lab))
    return torch.cat(coords), torch.cat(feats), torch.cat(labels)


def loss_of(logits: torch.Tensor, labels: torch.Tensor, pos_weight: float) -> torch.Tensor:
    return F.binary_cross_entropy_with_logits(logits, labels, pos_weight=torch.tensor(float(pos_weight)))


@torch.no_grad()
def validate(model, files: list[Path], p: dict[str, Any]) -> tuple[float, float, float]:
    """(scan IoU, map IoU, mean loss) of the network on the validation samples, not augmented."""
    model.eval()
    scan, cloud, losses = Confusion(), Confusion(), []
    for path in files:
        xyzt, indices, labels = S.to_points(network_input(S.load_sample(path), p["map"]))
        if not len(xyzt):
            continue
        coords, feats, target = batch_tensors([(xyzt, indices, labels)])
        logits = forward_points(model, coords, feats, p["voxel_size"])[:, 0]
        losses.append(float(loss_of(logits, target, p["pos_weight"])))
        is_scan = xyzt[:, 3] == 0
        moving = (logits > 0).numpy()
        scan.add(Confusion.of(moving[is_scan], labels[is_scan]))
        cloud.add(Confusion.of(moving[~is_scan], labels[~is_scan]))
    model.train()
    return scan.iou, cloud.iou, float(np.mean(losses)) if losses else float("nan")


def harness_eval(best: Path, config: TrainConfig, n_scans: int) -> dict[str, Any] | None:
    """The method with ``best.pt`` through the harness on the first ``n_scans`` of each validation sequence."""
    if n_scans <= 0:
        return None
    from mos4d_bench.methods.mapmos.method import MapMOSMethod
    from mos4d_bench.runner import run

    online, final, scans = Confusion(), Confusion(), {}
    for name in config.val:
        seq = config.open(name)
        seq = config.open(name, frames=(seq.frames[0], seq.frames[min(len(seq), n_scans) - 1] + 1))
        summary = run(MapMOSMethod(weights=str(best)), seq, max_range=50.0)
        online.add(Confusion(summary["online"]["tp"], summary["online"]["fp"], summary["online"]["fn"]))
        final.add(Confusion(summary["tp"], summary["fp"], summary["fn"]))
        scans[name] = len(seq)
    return {"iou_online": online.iou, "iou_final": final.iou, "scans": scans, "evaluation_range_m": [0.0, 50.0]}


def train(config: TrainConfig) -> dict[str, Any]:
    """Train MapMOS' network; returns the model card."""
    p = options(config.params)
    epochs = config.epochs or DEFAULT_EPOCHS
    torch.set_num_threads(int(p["threads"]))
    weights_dir = Path(__file__).resolve().parent / "weights"
    init = warmstart.resolve_init(p["init"], weights_dir) if p["init"] else None  # before any work
    seed_everything(config.seed, deterministic=True)
    out = config.out
    out.mkdir(parents=True, exist_ok=True)
    train_seqs, val_seqs = [config.open(s) for s in config.train], [config.open(s) for s in config.val]

    def cached(seq, stride: int) -> list[Path]:
        return S.cache_sequence(seq, p, out / "cache" / f"{seq.name}-{S.cache_key(seq, p, stride)}", stride)

    pool = [f for seq in train_seqs for f in cached(seq, int(p["stride"]))]
    pool = [f for f in pool if S.moving_fraction(S.load_sample(f)) >= 0.001]  # MapMOS skips such steps
    if not pool:
        raise ValueError("mapmos: no training scan has 0.1 % moving points or more")
    val_files = [f for seq in val_seqs for f in cached(seq, int(p["val_stride"]))]
    n_items = min(int(p["samples_per_epoch"]), len(pool))
    settings = {k: p[k] for k in SETTINGS}
    net_config = {"planes": p["planes"], "init_dim": int(p["init_dim"]), "in_channels": 1, "out_channels": 1}

    model = build_network(p["planes"], int(p["init_dim"]))
    if init is not None:  # loaded even with --resume: Run.open restores last.pt over it when there is one
        warm_start(model, init, p)
    init_record = warmstart.init_record(init, weights_dir)
    optimizer = torch.optim.Adam(model.parameters(), lr=float(p["lr"]), weight_decay=float(p["weight_decay"]))
    run = Run.open(config, model, optimizer, best_key="best_iou", sequences=train_seqs + val_seqs,
                   params={**p, "pool": len(pool), "init": init_record})

    def prepare(indices: np.ndarray, rng: np.random.Generator) -> list[tuple[np.ndarray, ...]]:
        parts = []
        for j in indices:
            part = S.augment(*S.to_points(network_input(S.load_sample(pool[int(j)]), p["map"])), rng)
            if len(part[0]) >= 100:  # MapMOS trains only on samples with enough points left
                parts.append(part)
        return parts

    def step(parts: list[tuple[np.ndarray, ...]]) -> float:
        if not parts:
            return 0.0
        coords, feats, labels = batch_tensors(parts)
        loss = loss_of(forward_points(model, coords, feats, p["voxel_size"])[:, 0], labels, p["pos_weight"])
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        return loss.item()

    def validation() -> Validation:
        scan_iou, map_iou, val_loss = validate(model, val_files, p)
        return Validation(scan_iou, val_loss, history={"val_iou_scan": scan_iou, "val_iou_map": map_iou},
                          curves={"val_iou": scan_iou, "val_iou_map": map_iou})

    def best_bundle(epoch: int, val: Validation) -> dict[str, Any]:
        return weights_bundle(model, settings, history=run.history.records(),
                              meta={"epoch": epoch, "val_iou_scan": val.score, "command": config.command()})

    # an epoch's items are drawn from the whole pool, a different part each epoch
    plan = Plan(name="mapmos", score_name="val IoU (scan points)", epochs=epochs, n_items=len(pool),
                batch=int(p["batch"]), per_epoch=n_items, seed=config.seed, budget_s=p["budget_s"],
                save_every=int(p["save_every"]), lr_at=lambda epoch: float(p["lr"]) * float(p["lr_decay"]) ** epoch,
                plateau=p["plateau"], min_epochs=int(p["min_epochs"]), plateau_column="val_iou")
    outcome = run_epochs(run, plan, Hooks(prepare, step, validation, best_bundle))
    progress, epochs = outcome.progress, outcome.epochs
    if not outcome.finished:
        return {"finished": False, "epoch": progress.epoch, "global_step": progress.global_step,
                "val_iou_scan": progress.best, "training_time_s": round(outcome.elapsed_s, 1)}
    evaluation = harness_eval(run.ckpt.best, config, int(p["eval_scans"]))
    card = {
        "method": "mapmos", "finished": True, "command": config.command(), "seed": config.seed,
        "data": {"root": str(config.data), "format": config.format, "train": config.train, "val": config.val},
        "val_iou_scan": progress.best, "best_epoch": progress.best_epoch, "epochs": epochs,
        "steps": progress.global_step, "training_time_s": round(outcome.elapsed_s, 1),
        "training_time_s_all_sittings": run.history.total_elapsed_s, "harness_eval": evaluation,
        "init": init_record, "settings": settings,
        "network": net_config | {"parameters": sum(t.numel() for t in model.parameters())},
        "optimisation": {"loss": "binary cross-entropy (scan and map points)", "pos_weight": p["pos_weight"],
                         "optimizer": "Adam", "lr": p["lr"], "lr_decay_per_epoch": p["lr_decay"],
                         "weight_decay": p["weight_decay"], "batch": p["batch"], "samples_per_epoch": n_items,
                         "pool": len(pool), "augmentation": "MapMOS': box crop, rotations, flips, scale, dropout"},
        "stopped": outcome.stopped, "hardware": hardware(), "sittings": run.history.records(),
    }
    write_model_card(out / "best", card, "MapMOS (mapmos) weights")
    return card
