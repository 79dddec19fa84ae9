"""What a block's furnishing helpers (furniture, yards) need of the block they build into.

A structural type, so that the helpers depend on this small interface and not on
:class:`~mos4d_bench.sim.block.Block`, which calls them (no import circle, type-only ones included).
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from mos4d_bench.sim.builder import SceneBuilder
from mos4d_bench.sim.terrain import BlockGround


class Site(Protocol):
    """A block under construction: its builder, ground, random stream and side geometry."""

    b: SceneBuilder
    bg: BlockGround
    d: Any  # the domain's parameters
    rng: np.random.Generator
    lo: np.ndarray
    hi: np.ndarray
    inner_hi: np.ndarray
    driveways: dict[int, list[tuple[float, float]]]

    def side(self, s: int) -> tuple[int, float, float, tuple[float, float]]: ...

    def xy(self, s: int, u: Any, a: Any) -> tuple[np.ndarray, np.ndarray]: ...

    def top(self, s: int, u: Any, a: Any) -> np.ndarray: ...

    def in_drive(self, s: int, u: np.ndarray) -> np.ndarray: ...

    def ground_height(self, xy: Any) -> float: ...

    def tree(self, base: np.ndarray, crown: float) -> None: ...
