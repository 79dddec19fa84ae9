"""MapMOS weights files and the settings they carry.

Three formats are read (``weights_format`` in a result's parameters):

- ``mapmos-lightning``: the MapMOS release (``mapmos.ckpt``, PyTorch Lightning): ``state_dict`` keys
  ``mos.MinkUNet.<key>`` and ``hyper_parameters``, ``dict(MapMOSConfig)`` as ``TrainingModule``
  saves it: ``data``, ``odometry``, ``mos``, ``training`` as pydantic config objects of the
  ``mapmos`` package (read as inert stand-ins, their fields under ``__dict__``; plain dicts work too).
- ``mos4d-bench``: written by ``mos4d-bench train mapmos``: ``state_dict`` (bare MinkUNet14 keys),
  ``config`` (architecture) and ``settings`` (what the model was trained with).
- ``minkunet-state-dict``: a bare state dict of the one-channel network; the paper's settings apply.

Settings and the release's names (``src/mapmos/config/config.py``): ``voxel_size`` (mos.voxel_size_mos),
``delay`` (mos.delay_mos), ``min_range`` / ``max_range`` (mos.min_range_mos / max_range_mos),
``belief_voxel_size`` (mos.voxel_size_belief), ``belief_range`` (mos.max_range_belief),
``map_voxel_size`` / ``map_points_per_voxel`` (odometry.voxel_size / max_points_per_voxel),
``map_min_range`` / ``map_max_range`` (data.min_range / max_range: KISS-ICP's range limits, which
also bound its local map). The network's voxel size binds (:data:`TRAINED`); the others are
defaults a user may change.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from mos4d_bench.methods.mapmos.network import build_network
from mos4d_bench.methods.mos4d.network import INIT_DIM, PLANES, MinkUNet14, strip_prefixes
from mos4d_bench.provenance import file_sha256
from mos4d_bench.weights import WeightsError, find_mapping, load_checkpoint_file, plain

# The release's defaults (MOSConfig, OdometryConfig, DataConfig) and the paper's full method.
PAPER: dict[str, Any] = {
    "voxel_size": 0.1, "delay": 10, "min_range": 0.0, "max_range": 50.0, "belief_voxel_size": 0.25,
    "belief_range": 150.0, "map_voxel_size": 0.5, "map_points_per_voxel": 20, "map_min_range": 3.0,
    "map_max_range": 100.0, "map": True, "belief": True,
}
TRAINED = ("voxel_size",)
# (section, release field) -> setting
RELEASE_NAMES: dict[tuple[str, str], str] = {
    ("mos", "voxel_size_mos"): "voxel_size", ("mos", "delay_mos"): "delay",
    ("mos", "min_range_mos"): "min_range", ("mos", "max_range_mos"): "max_range",
    ("mos", "voxel_size_belief"): "belief_voxel_size", ("mos", "max_range_belief"): "belief_range",
    ("odometry", "voxel_size"): "map_voxel_size", ("odometry", "max_points_per_voxel"): "map_points_per_voxel",
    ("data", "min_range"): "map_min_range", ("data", "max_range"): "map_max_range",
}


@dataclass
class MapmosWeights:
    """A weights file as read: the network's tensors, its architecture, its settings."""

    path: Path
    format: str
    state_dict: dict[str, torch.Tensor]
    settings: dict[str, Any]
    planes: tuple[int, ...] = PLANES
    init_dim: int = INIT_DIM
    sha256: str = ""
    foreign: list[str] = field(default_factory=list)
    notes: dict[str, Any] = field(default_factory=dict)  # release facts the harness does not apply (deskew)

    def model(self, device: str = "cpu") -> MinkUNet14:
        model = build_network(self.planes, self.init_dim)
        model.load_state_dict(self.state_dict)
        return model.to(device).eval()


def _section(hp: Mapping, name: str) -> Mapping:
    """A config section of the release's hyper_parameters: a pydantic object read as a stand-in keeps
    its fields under ``__dict__`` (v1 and v2 alike); a dumped config is a plain mapping."""
    sec = hp.get(name)
    if not isinstance(sec, Mapping):
        return {}
    inner = sec.get("__dict__")
    return inner if isinstance(inner, Mapping) else sec


def settings_from_hparams(hparams: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """The settings a MapMOS Lightning checkpoint's ``hyper_parameters`` fix, and notes (``deskew``)."""
    hp = find_mapping(plain(hparams), ("mos", "odometry", "data"))
    if hp is None:
        return {}, {}
    out: dict[str, Any] = {}
    for (section, key), ours in RELEASE_NAMES.items():
        value = _section(hp, section).get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            continue
        out[ours] = int(value) if ours in ("delay", "map_points_per_voxel") else float(value)
    notes = {}
    if "deskew" in _section(hp, "data"):
        notes["deskew"] = bool(_section(hp, "data")["deskew"])
    return out, notes


def network_state(state: Mapping[str, Any], path: Path, planes: tuple[int, ...], init_dim: int
                  ) -> dict[str, torch.Tensor]:
    """The one-channel MinkUNet14 tensors of a state dict (``mos.`` / ``model.`` / ``MinkUNet.`` stripped).

    Raises:
        WeightsError: naming the file and the first network key that is missing or has the wrong shape.
    """
    bare = {}
    for key, value in strip_prefixes(state, ("model.", "mos.", "module.")).items():
        bare[key[len("MinkUNet."):] if key.startswith("MinkUNet.") else key] = value
    reference = build_network(planes, init_dim).state_dict()
    out = {}
    for key, want in reference.items():
        got = bare.get(key)
        if not isinstance(got, torch.Tensor):
            raise WeightsError(f"{path}: not MapMOS weights: network key {key!r} is missing"
                               f" ({len(reference)} expected, {sum(k in bare for k in reference)} found)")
        if got.shape != want.shape:
            hint = " (a 4DMOS model has 3 outputs)" if key.startswith("final.") else ""
            raise WeightsError(f"{path}: network key {key!r} has shape {tuple(got.shape)}, MapMOS' one-channel "
                               f"MinkUNet14 (planes {list(planes)}) needs {tuple(want.shape)}{hint}")
        out[key] = got.float() if got.is_floating_point() else got
    return out


def read_weights(path: str | Path) -> MapmosWeights:
    """Read a MapMOS weights file of any of the three formats; never runs code from it."""
    path = Path(path)
    obj, foreign = load_checkpoint_file(path)
    if not isinstance(obj, Mapping):
        raise WeightsError(f"{path}: not MapMOS weights (the file holds a {type(obj).__name__}, not a mapping)")
    planes, init_dim, notes = PLANES, INIT_DIM, {}
    if isinstance(obj.get("state_dict"), Mapping) and isinstance(obj.get("config"), Mapping):
        fmt, config = "mos4d-bench", plain(obj["config"])
        try:
            planes = tuple(int(p) for p in config.get("planes", PLANES))
            init_dim = int(config.get("init_dim", INIT_DIM))
        except (TypeError, ValueError):
            raise WeightsError(f"{path}: its config names no valid network widths ({config.get('planes')!r})") from None
        if len(planes) != 8:
            raise WeightsError(f"{path}: its config names {len(planes)} network widths, MinkUNet14 has 8")
        stored = {k: v for k, v in plain(obj.get("settings") or {}).items() if k in PAPER}
        state = obj["state_dict"]
    elif isinstance(obj.get("state_dict"), Mapping):
        fmt, state = "mapmos-lightning", obj["state_dict"]
        stored, notes = settings_from_hparams(obj.get("hyper_parameters") or obj.get("hparams") or {})
    else:
        fmt, state, stored = "minkunet-state-dict", obj, {}
    state = network_state(state, path, planes, init_dim)
    return MapmosWeights(path, fmt, state, stored, planes, init_dim, file_sha256(path), foreign, notes)


def weights_bundle(model: MinkUNet14, settings: Mapping[str, Any], **extra: Any) -> dict[str, Any]:
    """A ``mos4d-bench`` weights file's contents (what ``mos4d-bench train mapmos`` writes as ``best.pt``)."""
    config = {"planes": list(model.planes), "init_dim": int(model.init_dim), "in_channels": 1, "out_channels": 1}
    return {"state_dict": model.state_dict(), "config": config, "settings": dict(settings), "method": "mapmos",
            **extra}
