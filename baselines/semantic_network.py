"""The networks a ``semantic-movable`` model folder may hold, named by its ``arch_cfg.yaml``'s ``arch``.

- ``SalsaNext`` (and a folder with no ``arch.name``, as the SalsaNext semantic release's): the
  release's network, 32-256 channels, 6.7 M parameters
  (:class:`~mos4d_bench.baselines.range_image.salsanext.SalsaNext`).
- ``RangeNet`` with ``arch.widths``: this project's small SalsaNext-style encoder-decoder, the
  backbone ``lmnet`` trains (:class:`~mos4d_bench.baselines.range_image.network.RangeNet`; not Milioto's
  RangeNet++), with one output per class and a softmax, as SalsaNext ends. At ``lmnet``'s widths
  it costs what ``lmnet``'s network costs, so the two range-image baselines differ in what they
  learn (classes or motion), not in their size; the full SalsaNext costs ~6x as much per scan on a
  CPU, its convolutions nearly all of it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from mos4d_bench.baselines.range_image.network import RangeNet
from mos4d_bench.baselines.range_image.salsanext import SalsaNext

SALSANEXT, RANGENET = "SalsaNext", "RangeNet"
DEFAULT_WIDTHS = (16, 16, 32, 64, 64)  # lmnet's (baselines/lmnet/train.py)


class SemanticRangeNet(RangeNet):
    """:class:`RangeNet` with ``nclasses`` outputs per pixel and a softmax over them."""

    def __init__(self, nclasses: int, in_channels: int, widths: tuple[int, ...] = DEFAULT_WIDTHS,
                 dropout: float = 0.1) -> None:
        super().__init__(in_channels, widths, dropout)
        self.head = nn.Conv2d(self.head.in_channels, nclasses, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.softmax(super().forward(x), dim=1)


def parse_widths(value: Any) -> tuple[int, ...] | None:
    """``"16-16-32-64-64"`` (or a list) -> widths; ``"salsanext"`` / None -> None (the release's SalsaNext)."""
    if value is None or str(value).lower() == SALSANEXT.lower():
        return None
    parts = value.split("-") if isinstance(value, str) else value
    try:
        widths = tuple(int(w) for w in parts)
    except (TypeError, ValueError):
        raise ValueError(f"widths: {value!r} is not 'salsanext' nor widths like 16-16-32-64-64") from None
    if len(widths) < 2 or any(w <= 0 for w in widths) or any(w % 4 for w in widths[1:]):
        raise ValueError(f"widths: {value!r}: at least two positive widths, all after the first multiples of 4")
    return widths


def arch_entry(widths: tuple[int, ...] | None, dropout: float) -> dict[str, Any]:
    """``arch_cfg.yaml``'s ``arch`` for a network."""
    if widths is None:
        return {"name": SALSANEXT, "dropout": float(dropout)}
    return {"name": RANGENET, "widths": list(widths), "dropout": float(dropout)}


def read_arch(arch: Any, where: str) -> tuple[str, tuple[int, ...] | None]:
    """(name, widths) of an ``arch`` section; a section that names neither network is one error naming ``where``."""
    arch = arch if isinstance(arch, Mapping) else {}
    name = str(arch.get("name") or SALSANEXT)
    if name == SALSANEXT:
        return name, None
    if name != RANGENET:
        raise ValueError(f"{where}: arch.name {name!r} is neither {SALSANEXT} nor {RANGENET}")
    if "widths" not in arch:
        raise ValueError(f"{where}: arch.name {RANGENET} needs arch.widths")
    return name, parse_widths(arch["widths"])


def build(widths: tuple[int, ...] | None, nclasses: int, in_channels: int = 5, dropout: float = 0.0) -> nn.Module:
    """The network: SalsaNext when ``widths`` is None, else a :class:`SemanticRangeNet` of those widths."""
    if widths is None:
        return SalsaNext(nclasses, in_channels, dropout) if dropout else SalsaNext(nclasses, in_channels)
    return SemanticRangeNet(nclasses, in_channels, widths, dropout)


def describe(widths: tuple[int, ...] | None) -> str:
    return SALSANEXT if widths is None else f"{RANGENET} {'-'.join(map(str, widths))}"
