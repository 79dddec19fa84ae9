"""The semantic SalsaNext's training data: SemanticKITTI's classes, cached range images, class weights, IoU, loss.

Used by :mod:`mos4d_bench.baselines.semantic_train`. A scan's raw SemanticKITTI ids go through
``semantic-kitti.yaml``'s ``learning_map`` to the 20 training classes (moving-* ids to their static
class); class 0 (unlabeled, outlier, other-structure, other-object), ids the map does not name and
empty pixels are ignored (-1). The model folder's ``arch_cfg.yaml`` and ``data_cfg.yaml`` are written
here too, in the layout :func:`~mos4d_bench.baselines.semantic_salsanext.read_semantic_release` reads.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from mos4d_bench.baselines.range_image.data import CachedSequence, reopen_cache
from mos4d_bench.baselines.range_image.projection import RangeProjection
from mos4d_bench.baselines.range_image.residuals import Normalisation, base_channels
from mos4d_bench.baselines.semantic_network import arch_entry, parse_widths
from mos4d_bench.labels import CLASS_NAMES, LEARNING_MAP, LEARNING_MAP_INV
from mos4d_bench.progress import track

# semantic-kitti.yaml's learning_map / learning_map_inv and the 20 classes: mos4d_bench.labels'
N_CLASSES = len(CLASS_NAMES)
EVAL_CLASSES = tuple(range(1, N_CLASSES))  # class 0 is ignored (learning_ignore)
CACHE_VERSION = "semantic-1"  # bump when the cached images or labels change
KNN = {"knn": 5, "search": 5, "sigma": 1.0, "cutoff": 1.0}  # RangeNet++ / SalsaNext post.KNN.params


def learning_table() -> np.ndarray:
    """(65536,) int8: raw id -> training class, -1 for class 0 (ignored) and ids the map does not name."""
    table = np.full(1 << 16, -1, dtype=np.int8)
    for raw, cls in LEARNING_MAP.items():
        table[raw] = cls if cls else -1
    return table


def cache_semantic(seq, projection: RangeProjection, folder: Path, stride: int = 1) -> CachedSequence:
    """Compute (or reopen) every ``stride``-th scan's raw 5-channel image and its pixel classes.

    ``inputs`` (n, 5, H, W) float16, zero outside the projection's mask; ``labels`` (n, H, W)
    int8, the training class of the pixel's point, -1 for empty and ignored pixels. A cache is
    complete once ``done.json`` exists; an interrupted one is rebuilt.
    """
    cached = reopen_cache(seq.name, folder)
    if cached is not None:
        return cached
    chosen = list(range(0, len(seq), stride))
    inputs = np.lib.format.open_memmap(folder / "inputs.npy", mode="w+", dtype=np.float16,
                                       shape=(len(chosen), 5, projection.H, projection.W))
    labels = np.lib.format.open_memmap(folder / "labels.npy", mode="w+", dtype=np.int8,
                                       shape=(len(chosen), projection.H, projection.W))
    table = learning_table()
    for row, i in enumerate(track(chosen, description=f"caching semantic inputs of sequence {seq.name}")):
        scan = seq[i]
        if scan.semantic is None:
            raise ValueError(f"sequence {seq.name} scan {scan.index} has no semantic labels; "
                             "semantic-movable training needs them")
        proj = projection.project(scan.points4())
        inputs[row] = base_channels(proj)
        pixel_labels = np.full(proj.index.shape, -1, dtype=np.int8)
        pixel_labels[proj.mask] = table[np.asarray(scan.semantic, np.int64)[proj.index[proj.mask]] & 0xFFFF]
        labels[row] = pixel_labels
    inputs.flush()
    labels.flush()
    frames = [seq.frames[i] for i in chosen]
    (folder / "done.json").write_text(json.dumps({"sequence": seq.name, "frames": frames}))
    return CachedSequence(seq.name, inputs, labels, frames)


def class_counts(caches: list[CachedSequence]) -> np.ndarray:
    """(20,) labelled pixels per class over the caches (class 0 is never labelled: 0)."""
    counts = np.zeros(N_CLASSES + 1, np.int64)
    for cache in caches:
        for i in range(len(cache)):
            counts += np.bincount(np.asarray(cache.labels[i]).ravel().astype(np.int64) + 1,
                                  minlength=N_CLASSES + 1)[:N_CLASSES + 1]
    return counts[1:]


def class_weights(counts: np.ndarray, epsilon: float = 1e-3) -> np.ndarray:
    """``1 / sqrt(f_c + epsilon)`` with ``f_c`` a class's share of the labelled pixels; 0 for class 0
    and for classes without pixels.

    >>> [round(float(w), 4) for w in class_weights(np.array([0, 75, 25, 0]), epsilon=0.0)]
    [0.0, 1.1547, 2.0, 0.0]
    """
    counts = np.asarray(counts, np.float64).copy()
    counts[0] = 0.0
    freq = counts / max(counts.sum(), 1.0)
    weights = np.zeros(len(counts))
    seen = counts > 0
    weights[seen] = 1.0 / np.sqrt(freq[seen] + float(epsilon))
    return weights.astype(np.float32)


def confusion_matrix(pred: np.ndarray, labels: np.ndarray, n: int = N_CLASSES) -> np.ndarray:
    """(n, n) int64 counts ``[ground truth, prediction]`` of the pixels or points labelled 0..n-1 (-1: ignored)."""
    labels, pred = np.asarray(labels).ravel().astype(np.int64), np.asarray(pred).ravel().astype(np.int64)
    keep = labels >= 0
    return np.bincount(labels[keep] * n + pred[keep], minlength=n * n).reshape(n, n)


def class_iou(conf: np.ndarray, classes: tuple[int, ...] = EVAL_CLASSES) -> dict[str, Any]:
    """Per-class IoU of a ``[truth, prediction]`` confusion matrix and their mean over the classes present.

    A class's IoU is TP / (TP + FP + FN) over labelled elements only (a prediction on an ignored
    one never counts, as semantic-kitti-api's ``iouEval``); classes with no ground-truth element
    have no IoU (None), are left out of the mean and listed in ``absent``.

    >>> conf = np.array([[0, 0, 0], [0, 3, 1], [0, 2, 4]])
    >>> r = class_iou(conf, classes=(1, 2))
    >>> [round(v, 4) for v in r["iou"].values()], round(r["miou"], 4)
    ([0.5, 0.5714], 0.5357)
    """
    conf = np.asarray(conf, np.int64)
    names = CLASS_NAMES if len(conf) == N_CLASSES else tuple(str(c) for c in range(len(conf)))
    tp, truth, predicted = np.diag(conf), conf.sum(1), conf.sum(0)
    iou = {names[c]: float(tp[c] / (truth[c] + predicted[c] - tp[c])) if truth[c] else None for c in classes}
    present = [v for v in iou.values() if v is not None]
    return {"miou": float(np.mean(present)) if present else float("nan"), "iou": iou,
            "absent": [names[c] for c in classes if not truth[c]]}


def pad16(x: torch.Tensor, y: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Pad H and W to multiples of 16 (SalsaNext's four poolings): inputs with 0, labels with -1 (ignored)."""
    h, w = x.shape[-2:]
    pad = (0, (-w) % 16, 0, (-h) % 16)
    if not any(pad):
        return x, y
    return F.pad(x, pad), (F.pad(y, pad, value=-1) if y is not None else None)


def weighted_nll(probs: torch.Tensor, labels: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Weighted mean NLL of the log-probabilities over labelled pixels (SalsaNext's ``NLLLoss(weight)``)."""
    keep = labels >= 0
    if not keep.any():
        return probs.sum() * 0.0
    target = labels.clamp(min=0)
    total = F.nll_loss(torch.log(probs.clamp(min=1e-8)), target, weight=weight, ignore_index=-1, reduction="none")
    norm = (weight[target] * keep).sum()
    if float(norm) == 0.0:  # only classes of weight 0 (absent from training)
        return probs.sum() * 0.0
    return (total * keep).sum() / norm


def arch_cfg(geometry: dict[str, Any], norm: Normalisation, sensor: str | None, opts: dict[str, Any],
             epochs: int) -> dict[str, Any]:
    """The release's ``arch_cfg.yaml`` content for this run (what :func:`read_semantic_release` reads, and more)."""
    return {
        "arch": arch_entry(parse_widths(opts.get("widths")), float(opts["dropout"])),
        "dataset": {"labels": "kitti", "scans": "kitti",
                    "sensor": {"name": sensor or "unknown", "type": "spherical", "fov_up": float(geometry["fov_up"]),
                               "fov_down": float(geometry["fov_down"]),
                               "img_prop": {"width": int(geometry["W"]), "height": int(geometry["H"])},
                               "img_means": [float(v) for v in norm.mean], "img_stds": [float(v) for v in norm.std]}},
        "post": {"CRF": {"use": False}, "KNN": {"use": True, "params": dict(KNN)}},
        "train": {"loss": "xentropy", "optimizer": "Adam", "max_epochs": int(epochs), "lr": float(opts["lr"]),
                  "w_decay": float(opts["weight_decay"]), "batch_size": int(opts["batch"]),
                  "epsilon_w": float(opts["epsilon_w"]), "crop_columns": int(opts["crop"])},
    }


def data_cfg(config: Any) -> dict[str, Any]:
    """The release's ``data_cfg.yaml``: semantic-kitti.yaml's maps and this run's split."""
    return {"name": "kitti", "labels": {int(k): CLASS_NAMES[LEARNING_MAP[k]] if LEARNING_MAP[k] else "unlabeled"
                                        for k in LEARNING_MAP},
            "learning_map": dict(LEARNING_MAP), "learning_map_inv": dict(LEARNING_MAP_INV),
            "learning_ignore": {c: c == 0 for c in range(N_CLASSES)},
            "split": {"train": list(config.train), "valid": list(config.val)}}


def write_yaml(path: Path, content: dict[str, Any]) -> None:
    import yaml

    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(yaml.safe_dump(content, sort_keys=False))
    tmp.replace(path)
