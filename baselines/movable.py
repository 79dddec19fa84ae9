"""``movable``: the movable-class oracle, "semantic segmentation is not motion segmentation".

Every point of a class that *can* move (cars, trucks, buses, two-wheelers, people, other
vehicles, and all their moving ids) is labelled moving, using ground-truth semantics.
Parked cars and standing people are false positives, which is the point of the row:
on SemanticKITTI the same idea with SalsaNext semantics scores 4.4 % IoU_MOS.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mos4d_bench.labels import MOVABLE_CLASSES, MOVING_IDS
from mos4d_bench.method import Method, SequenceInfo
from mos4d_bench.types import StepOutput

__all__ = ["MOVABLE_CLASSES", "MOVING_IDS", "MovableMethod"]  # the ids are mos4d_bench.labels'


class MovableMethod(Method):
    """Labels every point of a movable semantic class as moving (an oracle: reads semantics).

    Args:
        ids: raw semantic ids to mark, ``+``-separated (e.g. ``"10+18"``); default: all of
            :data:`MOVABLE_CLASSES` plus :data:`MOVING_IDS`.
    """

    name = "movable"
    oracle = True

    context = 0

    def __init__(self, ids: str | int | None = None) -> None:
        if ids is None:
            chosen = (*MOVABLE_CLASSES.values(), *MOVING_IDS)
        else:
            chosen = tuple(int(i) for i in str(ids).split("+") if i.strip())
        self.ids = tuple(sorted(set(chosen)))
        self._table = np.zeros(1 << 16, dtype=np.float32)
        self._table[list(self.ids)] = 1.0
        self._semantic: np.ndarray | None = None

    def params(self) -> dict[str, Any]:
        return {"ids": "+".join(map(str, self.ids))}

    def reset(self, info: SequenceInfo) -> None:
        self._semantic = None

    def see_truth(self, labels: np.ndarray | None, semantic: np.ndarray | None) -> None:
        self._semantic = semantic

    def step(self, observation: dict[str, Any]) -> StepOutput:
        n = len(observation["points"])
        semantic, self._semantic = self._semantic, None
        if semantic is None:
            raise RuntimeError("movable: no ground-truth semantics for this scan (an unlabeled sequence, "
                               "or a runner that does not call see_truth)")
        if len(semantic) != n:
            raise RuntimeError(f"movable: {len(semantic)} semantic ids but the scan has {n} points")
        return StepOutput(self._table[np.asarray(semantic, dtype=np.int64) & 0xFFFF])
