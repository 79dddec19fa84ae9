"""The YAML files and state dicts of SalsaNext-style release folders (LiDAR-MOS's and the semantic one's).

Errors are :class:`~mos4d_bench.weights.WeightsError` naming the file: a folder a user passes is data.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from torch import nn

from mos4d_bench.weights import WeightsError, WeightsNotFoundError

RELEASE_WEIGHTS = "SalsaNext_valid_best"


def check_state(net: nn.Module, state: Mapping[str, Any], path: Path) -> None:
    """Raise naming the file and the first key of ``net`` that ``state`` lacks or has in another shape."""
    for key, want in net.state_dict().items():
        got = state.get(key)
        if not isinstance(got, torch.Tensor):
            raise WeightsError(f"{path}: network key {key!r} is missing ({sum(k in state for k in net.state_dict())} "
                               f"of {len(net.state_dict())} found)")
        if got.shape != want.shape:
            raise WeightsError(f"{path}: network key {key!r} has shape {tuple(got.shape)}, the network needs "
                               f"{tuple(want.shape)}")


def read_yaml(path: Path) -> dict[str, Any]:
    """A YAML mapping read safely (no tags that build objects); errors name the file."""
    try:
        import yaml
    except ImportError:
        raise WeightsError(f"{path}: reading a LiDAR-MOS model folder needs PyYAML (pip install pyyaml)") from None
    if not path.is_file():
        raise WeightsNotFoundError(f"{path} not found (a LiDAR-MOS model folder holds {RELEASE_WEIGHTS}, "
                                   "arch_cfg.yaml and data_cfg.yaml)")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise WeightsError(f"{path}: not valid YAML ({' '.join(str(exc).split())[:120]})") from None
    if not isinstance(data, dict):
        raise WeightsError(f"{path}: expected a YAML mapping")
    return data


def get(cfg: Mapping[str, Any], dotted: str, path: Path) -> Any:
    """``cfg[a][b]...`` for ``dotted`` ``"a.b..."``; a missing step is an error naming ``path``."""
    node: Any = cfg
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise WeightsError(f"{path}: missing {dotted}")
        node = node[part]
    return node
