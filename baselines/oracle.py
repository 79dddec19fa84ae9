"""The ground-truth oracle: an upper bound, and a fixture for scorer tests.

It is the only kind of method the runner hands labels to (through
:meth:`~mos4d_bench.method.Method.see_truth`, before each ``step``); observations
never carry them. Every table marks oracle rows.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mos4d_bench.method import Method, SequenceInfo
from mos4d_bench.types import MOVING, StepOutput


class OracleMethod(Method):
    """Labels each point with its ground truth (ignored points are labelled static)."""

    name = "oracle"
    oracle = True

    context = 0

    def __init__(self) -> None:
        self._labels: np.ndarray | None = None

    def reset(self, info: SequenceInfo) -> None:
        self._labels = None

    def see_truth(self, labels: np.ndarray | None, semantic: np.ndarray | None) -> None:
        self._labels = labels

    def step(self, observation: dict[str, Any]) -> StepOutput:
        n = len(observation["points"])
        if self._labels is None:
            raise RuntimeError("oracle: no ground truth for this scan "
                               "(an unlabeled sequence, or a runner that does not call see_truth)")
        if len(self._labels) != n:
            raise RuntimeError(f"oracle: ground truth has {len(self._labels)} labels but the scan has {n} points")
        scores = (self._labels == MOVING).astype(np.float32)
        self._labels = None
        return StepOutput(scores)
