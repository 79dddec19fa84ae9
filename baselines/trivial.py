"""Trivial reference methods for the harness itself: ``static`` and ``random``.

They bound a leaderboard from below and exercise the step API in tests:
``static`` labels every point static (IoU_MOS 0 wherever something moves) and
``random:p=...`` labels each point moving with probability ``p``, seeded.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mos4d_bench.method import Method, SequenceInfo
from mos4d_bench.types import StepOutput


class StaticMethod(Method):
    """Every point static: the score a method gets for doing nothing."""

    name = "static"
    context = 0

    def step(self, observation: dict[str, Any]) -> StepOutput:
        return StepOutput(np.zeros(len(observation["points"]), dtype=np.float32))


class RandomMethod(Method):
    """Each point moving with probability ``p``, from a generator seeded per sequence.

    Args:
        p: probability that a point is labelled moving.
        seed: seed of the generator; ``reset`` restarts it, so runs repeat exactly.
    """

    name = "random"
    # context stays None: a scan's draws depend on how many were drawn since reset.

    def __init__(self, p: float = 0.5, seed: int = 0) -> None:
        if not 0.0 <= float(p) <= 1.0:
            raise ValueError(f"random: p must lie in [0, 1], got {p}")
        self.p = float(p)
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)

    def params(self) -> dict[str, Any]:
        return {"p": self.p, "seed": self.seed}

    def reset(self, info: SequenceInfo) -> None:
        self._rng = np.random.default_rng(self.seed)

    def step(self, observation: dict[str, Any]) -> StepOutput:
        n = len(observation["points"])
        return StepOutput((self._rng.random(n) < self.p).astype(np.float32))
