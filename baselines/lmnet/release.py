"""LiDAR-MOS release model folders (``model_salsanext_residual_8`` etc.) and this project's lmnet files.

A release folder holds what ``mos_SalsaNext/train/tasks/semantic/train.py`` writes:

- ``SalsaNext_valid_best``: ``torch.save({"epoch", "state_dict", "optimizer", "info", "scheduler"})``
  of the model wrapped in ``nn.DataParallel`` (keys ``module.<key>``); read without running code.
- ``arch_cfg.yaml``: ``dataset.sensor`` (``fov_up``, ``fov_down``, ``img_prop.width/height``,
  ``img_means``, ``img_stds`` of range, x, y, z, remission), ``train.n_input_scans`` and
  ``train.residual`` (5 + N input channels), ``post.KNN`` (``use``; ``params``: ``knn``,
  ``search``, ``sigma``, ``cutoff``).
- ``data_cfg.yaml``: ``learning_map_inv`` (class -> SemanticKITTI id: 0 unlabeled, 9 static,
  251 moving) and ``learning_ignore``.

Both kinds become an :class:`LMNetWeights`: the network, its tensors, and the settings it
fixes (``settings``), each a default of the ``lmnet`` method.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from mos4d_bench.baselines.range_image.network import RangeNet
from mos4d_bench.baselines.range_image.release_files import RELEASE_WEIGHTS, check_state, get, read_yaml
from mos4d_bench.baselines.range_image.salsanext import SalsaNext, strip_data_parallel
from mos4d_bench.provenance import file_sha256
from mos4d_bench.weights import WeightsError, WeightsNotFoundError, load_checkpoint_file, plain

# The residual images' range limits: LiDAR-MOS config/data_preparing.yaml (not in arch_cfg.yaml).
RELEASE_RESIDUAL_RANGE = (2.0, 50.0)


@dataclass
class LMNetWeights:
    """A network (``build()``), its tensors, what its output means and the settings it fixes.

    ``output`` is ``"moving_logit"`` (this project's RangeNet: one logit per pixel) or
    ``"class_probs"`` (SalsaNext: a softmax over ``classes``, of which ``moving`` are moving).
    """

    path: Path
    format: str
    variant: str
    build: Callable[[], nn.Module]
    state_dict: dict[str, torch.Tensor]
    settings: dict[str, Any]
    output: str = "moving_logit"
    moving: list[int] = field(default_factory=list)
    nclasses: int = 1
    sha256: str = ""

    def model(self) -> nn.Module:
        net = self.build()
        net.load_state_dict({k: v.to(net.state_dict()[k].dtype) for k, v in self.state_dict.items()
                             if k in net.state_dict()})
        return net


def is_release(path: str | Path) -> bool:
    """A release model folder, or its ``SalsaNext_valid_best`` next to an ``arch_cfg.yaml``."""
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    return (folder / "arch_cfg.yaml").is_file() and (path.is_dir() or path.name.startswith("SalsaNext"))


def read_release(path: str | Path) -> LMNetWeights:
    """Read a LiDAR-MOS SalsaNext model folder."""
    path = Path(path)
    folder, weights_file = (path, path / RELEASE_WEIGHTS) if path.is_dir() else (path.parent, path)
    arch_path, data_path = folder / "arch_cfg.yaml", folder / "data_cfg.yaml"
    arch, data = read_yaml(arch_path), read_yaml(data_path)
    if not get(arch, "train.residual", arch_path):
        raise WeightsError(f"{arch_path}: train.residual is false (stacked scans, not residual images): "
                           "only LMNet's residual-image models are supported")
    n_res = int(get(arch, "train.n_input_scans", arch_path))
    sensor = get(arch, "dataset.sensor", arch_path)
    means, stds = list(get(sensor, "img_means", arch_path)), list(get(sensor, "img_stds", arch_path))
    if len(means) != 5 or len(stds) != 5:
        raise WeightsError(f"{arch_path}: img_means and img_stds need 5 values (range, x, y, z, remission)")
    inv = {int(k): int(v) for k, v in dict(get(data, "learning_map_inv", data_path)).items()}
    classes = sorted(inv)
    if classes != list(range(len(classes))):
        raise WeightsError(f"{data_path}: learning_map_inv must number the classes 0..n-1, got {classes}")
    moving = [c for c in classes if inv[c] > 250]  # SemanticKITTI: ids above 250 are moving
    if not moving:
        raise WeightsError(f"{data_path}: no class of learning_map_inv maps to a moving id (> 250)")
    knn = (arch.get("post") or {}).get("KNN") or {}
    params = knn.get("params") or {}
    settings = {
        "H": int(get(sensor, "img_prop.height", arch_path)), "W": int(get(sensor, "img_prop.width", arch_path)),
        "fov_up": float(get(sensor, "fov_up", arch_path)), "fov_down": float(get(sensor, "fov_down", arch_path)),
        "n_residuals": n_res, "mean": [float(v) for v in means], "std": [float(v) for v in stds],
        "convention": "lmnet", "vote": "hard", "knn": bool(knn.get("use", False)),
        **{ours: params[theirs] for ours, theirs in (("k", "knn"), ("search", "search"), ("sigma", "sigma"),
                                                     ("cutoff", "cutoff")) if theirs in params},
    }
    obj, _ = load_checkpoint_file(weights_file)
    state = obj.get("state_dict", obj) if isinstance(obj, Mapping) else None
    if not isinstance(state, Mapping):
        raise WeightsError(f"{weights_file}: not a SalsaNext checkpoint (no state_dict)")
    state = strip_data_parallel(dict(state))
    nclasses, depth = len(classes), 5 + n_res
    weights = LMNetWeights(folder, "lidar-mos-salsanext", "salsanext", lambda: SalsaNext(nclasses, depth), state,
                           settings, "class_probs", moving, nclasses, file_sha256(weights_file))
    check_state(weights.build(), state, weights_file)
    return weights


def read_bundle(path: str | Path) -> LMNetWeights:
    """Read a weights file of ``mos4d-bench train lmnet`` (the small RangeNet)."""
    path = Path(path)
    bundle, _ = load_checkpoint_file(path)
    return from_bundle(bundle, path, file_sha256(path))


def from_bundle(bundle: Any, path: Path, sha256: str = "") -> LMNetWeights:
    if not isinstance(bundle, Mapping) or not isinstance(bundle.get("state_dict"), Mapping) or "config" not in bundle:
        raise WeightsError(f"{path}: not an lmnet weights file (a mapping with state_dict, config and norm) "
                           "nor a LiDAR-MOS model folder")
    config, norm = plain(bundle["config"]), plain(bundle.get("norm") or {})
    lacking = [k for k in ("n_residuals", "widths") if k not in config]
    if lacking:
        raise WeightsError(f"{path}: not an lmnet weights file (its config lacks {', '.join(lacking)})")
    settings = {"n_residuals": int(config["n_residuals"]), "min_range": float(config.get("min_range", 2.0)),
                "max_range": float(config.get("max_range", 50.0)),
                # Files written before conventions existed were made with this project's first one.
                "convention": config.get("convention", "v1")}
    if norm:
        settings.update(mean=[float(v) for v in norm["mean"]], std=[float(v) for v in norm["std"]])
    depth, widths, dropout = 5 + settings["n_residuals"], tuple(config["widths"]), float(config.get("dropout", 0.0))
    weights = LMNetWeights(path, "mos4d-bench", "rangenet", lambda: RangeNet(depth, widths, dropout),
                           dict(bundle["state_dict"]), settings, sha256=sha256)
    check_state(weights.build(), weights.state_dict, path)
    return weights


def read_weights(path: str | Path) -> LMNetWeights:
    """Either kind, by what ``path`` is."""
    path = Path(path)
    if not path.exists():
        raise WeightsNotFoundError(f"lmnet: weights {path} not found")
    if is_release(path):
        return read_release(path)
    if path.is_dir():
        raise WeightsError(f"{path}: not a LiDAR-MOS model folder (no arch_cfg.yaml)")
    return read_bundle(path)
