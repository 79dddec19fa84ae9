"""A SalsaNext semantic segmenter (Cortinhal et al. 2020) for ``semantic-movable:weights=FOLDER``.

It reads the SalsaNext semantic release's model folder, the layout its ``train.py`` writes and its
``infer.py`` reads (RangeNet++'s, without the DarkNet backbone files):

- ``SalsaNext_valid_best`` (or ``SalsaNext``): ``torch.save({"state_dict", ...})`` of the network
  wrapped in ``nn.DataParallel``; read as data (:func:`mos4d_bench.weights.load_checkpoint_file`:
  ``weights_only`` first, then the restricted reader, never code from the file);
- ``arch_cfg.yaml``: ``dataset.sensor`` (``fov_up``, ``fov_down``, ``img_prop.width/height``,
  ``img_means``, ``img_stds`` of range, x, y, z, remission) and ``post.KNN``;
- ``data_cfg.yaml``: ``learning_map_inv``, class -> raw SemanticKITTI id (20 classes).

A scan is projected to a range image as RangeNet++'s ``laserscan.py`` does (the ``lmnet``
convention of :mod:`mos4d_bench.baselines.range_image.projection`, which LiDAR-MOS copied from it),
the five channels normalised with the release's means and stds and zero outside the mask; the
network (the release's SalsaNext with 20 classes and 5 input channels, or the small one that
``arch: {name: RangeNet, widths}`` names: :mod:`mos4d_bench.baselines.semantic_network`) labels
pixels, and RangeNet++'s kNN (its hard votes among classes 1.., as ``postproc/KNN.py``) carries
the labels back to every point. The result is raw ids.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from mos4d_bench.baselines.range_image.postprocess import rangenet_knn_votes
from mos4d_bench.baselines.range_image.projection import RangeProjection
from mos4d_bench.baselines.range_image.release_files import check_state, get, read_yaml
from mos4d_bench.baselines.range_image.residuals import Normalisation, base_channels, normalise
from mos4d_bench.baselines.range_image.salsanext import strip_data_parallel
from mos4d_bench.baselines.semantic_network import build, describe, read_arch
from mos4d_bench.method import SequenceInfo
from mos4d_bench.provenance import file_sha256
from mos4d_bench.weights import WeightsError, WeightsNotFoundError, load_checkpoint_file, resolve_settings

CHECKPOINT_NAMES = ("SalsaNext_valid_best", "SalsaNext")
DEFAULTS: dict[str, Any] = {"H": None, "W": None, "fov_up": None, "fov_down": None, "knn": True, "k": 5,
                            "search": 5, "sigma": 1.0, "cutoff": 1.0}
GEOMETRY = ("H", "W", "fov_up", "fov_down")


def read_semantic_release(path: str | Path) -> dict[str, Any]:
    """The folder's network tensors, settings, normalisation and class -> raw id map; errors name the file."""
    path = Path(path)
    if not path.exists():
        raise WeightsNotFoundError(f"semantic-movable: weights {path} not found (a SalsaNext semantic model folder "
                                   f"holds {' or '.join(CHECKPOINT_NAMES)}, arch_cfg.yaml and data_cfg.yaml)")
    folder = path if path.is_dir() else path.parent
    weights_file = path
    if path.is_dir():
        weights_file = next((folder / n for n in CHECKPOINT_NAMES if (folder / n).is_file()), None)
    if weights_file is None:
        raise WeightsNotFoundError(f"{folder}: no {' or '.join(CHECKPOINT_NAMES)} checkpoint")
    arch_path, data_path = folder / "arch_cfg.yaml", folder / "data_cfg.yaml"
    arch, data = read_yaml(arch_path), read_yaml(data_path)
    sensor = get(arch, "dataset.sensor", arch_path)
    means, stds = list(get(sensor, "img_means", arch_path)), list(get(sensor, "img_stds", arch_path))
    if len(means) != 5 or len(stds) != 5:
        raise WeightsError(f"{arch_path}: img_means and img_stds need 5 values (range, x, y, z, remission)")
    inv = {int(k): int(v) for k, v in dict(get(data, "learning_map_inv", data_path)).items()}
    if sorted(inv) != list(range(len(inv))) or len(inv) < 2:
        raise WeightsError(f"{data_path}: learning_map_inv must number the classes 0..n-1, got {sorted(inv)}")
    try:
        _, widths = read_arch(arch.get("arch"), str(arch_path))
    except ValueError as e:
        raise WeightsError(str(e)) from None
    knn = (arch.get("post") or {}).get("KNN") or {}
    params = knn.get("params") or {}
    settings = {"H": int(get(sensor, "img_prop.height", arch_path)),
                "W": int(get(sensor, "img_prop.width", arch_path)),
                "fov_up": float(get(sensor, "fov_up", arch_path)),
                "fov_down": float(get(sensor, "fov_down", arch_path)),
                "knn": bool(knn.get("use", False)),
                **{ours: params[theirs] for ours, theirs in (("k", "knn"), ("search", "search"), ("sigma", "sigma"),
                                                             ("cutoff", "cutoff")) if theirs in params}}
    obj, _ = load_checkpoint_file(weights_file)
    state = obj.get("state_dict", obj) if isinstance(obj, Mapping) else None
    if not isinstance(state, Mapping):
        raise WeightsError(f"{weights_file}: not a SalsaNext checkpoint (no state_dict)")
    state = strip_data_parallel(dict(state))
    check_state(build(widths, len(inv)), state, weights_file)
    return {"folder": folder, "file": weights_file, "state": state, "settings": settings, "classes": inv,
            "widths": widths,
            "norm": Normalisation(np.asarray(means, np.float32), np.asarray(stds, np.float32)),
            "sha256": file_sha256(weights_file)}


class SemanticSalsaNext:
    """Raw SemanticKITTI ids for every point of a scan from a SalsaNext semantic model folder.

    Args:
        weights: the model folder (or its checkpoint file beside the two YAML files).
        H, W, fov_up, fov_down: range-image geometry; the folder fixes it (``strict``), else the sensor's.
        knn, k, search, sigma, cutoff: RangeNet++'s kNN back-projection (the folder's ``post.KNN``).
        strict: refuse a geometry that contradicts the folder's.
        device: torch device.
    """

    def __init__(self, weights: str | Path, H: int | None = None, W: int | None = None, fov_up: float | None = None,
                 fov_down: float | None = None, knn: bool | None = None, k: int | None = None,
                 search: int | None = None, sigma: float | None = None, cutoff: float | None = None,
                 strict: bool = True, device: str = "cpu") -> None:
        self.weights = str(weights)
        self.loaded = read_semantic_release(weights)
        user = {"H": H, "W": W, "fov_up": fov_up, "fov_down": fov_down, "knn": knn, "k": k, "search": search,
                "sigma": sigma, "cutoff": cutoff}
        self.settings, self.sources = resolve_settings(DEFAULTS, user, self.loaded["settings"], binding=GEOMETRY,
                                                       strict=bool(strict), file=self.weights)
        self.sources.update(weights="user", weights_sha256="weights")
        self.strict, self.device = bool(strict), device
        classes = self.loaded["classes"]
        self.class_to_id = np.asarray([classes[c] for c in range(len(classes))], dtype=np.int64)
        self.model = build(self.loaded["widths"], len(classes))
        self.model.load_state_dict(self.loaded["state"])
        # channels-last convolutions run ~10 % faster on CPU (oneDNN), as lmnet's; the revalidation of the
        # tables' semantic-movable cells found the same classes on every probed scan.
        self.model.to(device, memory_format=torch.channels_last).eval()
        self.projection: RangeProjection | None = None

    def params(self) -> dict[str, Any]:
        s = self.settings
        if self.projection is not None:  # the geometry resolved at reset
            s = {**s, **{k: getattr(self.projection, k) for k in GEOMETRY}}
        # the network only where it is not the release's SalsaNext (whose rows were written without it)
        network = {} if self.loaded["widths"] is None else {"network": describe(self.loaded["widths"])}
        return {"weights": self.weights, **s, "strict": self.strict, "device": self.device,
                "weights_format": "salsanext-semantic", **network, "weights_sha256": self.loaded["sha256"]}

    def param_sources(self) -> dict[str, str]:
        return dict(self.sources)

    def reset(self, info: SequenceInfo) -> None:
        meta = info.provenance.get("meta") or {}
        geometry = {k: self.settings[k] for k in GEOMETRY}
        self.projection = RangeProjection.for_sensor(info.sensor or meta.get("sensor"), meta, convention="lmnet",
                                                     **geometry)

    def pixel_classes(self, x: np.ndarray) -> np.ndarray:
        """(H, W) argmax class of a (5, H, W) input."""
        h, w = x.shape[-2:]
        with torch.inference_mode():
            batch = F.pad(torch.from_numpy(x)[None].to(self.device), (0, (-w) % 16, 0, (-h) % 16))
            probs = self.model(batch.contiguous(memory_format=torch.channels_last))[0, :, :h, :w]
        return probs.argmax(0).cpu().numpy()

    def predict(self, points: np.ndarray) -> np.ndarray:
        """(M,) raw SemanticKITTI ids of a scan's (M, 4) points."""
        if self.projection is None:
            raise RuntimeError("semantic-movable: reset(sequence_info) must be called before step")
        points = np.asarray(points, dtype=np.float32)
        if len(points) == 0:
            return np.zeros(0, np.int64)
        proj = self.projection.project(points)
        labels = self.pixel_classes(normalise(base_channels(proj), proj.mask, self.loaded["norm"]))
        if not self.settings["knn"]:
            return self.class_to_id[labels[proj.py, proj.px]]
        s = self.settings
        votes = rangenet_knn_votes(proj.range, labels, proj.py, proj.px, proj.depth, len(self.class_to_id),
                                   k=int(s["k"]), search=int(s["search"]), sigma=float(s["sigma"]),
                                   cutoff=float(s["cutoff"]))
        # RangeNet++: the most-voted class among 1.. (never 0, unlabeled), the lowest on ties
        return self.class_to_id[votes[:, 1:].argmax(1) + 1]
