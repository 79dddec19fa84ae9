"""``semantic-movable``: a semantic segmenter's classes mapped to moving (the paper's "SalsaNext (movable classes)").

Every point a semantic segmentation puts in a movable class (car, bicycle, bus, motorcycle,
truck, other-vehicle, person, bicyclist, motorcyclist, and every moving-* id: the ids of the
``movable`` oracle, :data:`~mos4d_bench.baselines.movable.MOVABLE_CLASSES`) is called moving.
Unlike the ``movable`` oracle, the classes are predicted, not read from the ground truth:

- ``semantic-movable:dir=PRED`` replays imported semantic predictions,
  ``PRED/sequences/XX/predictions/NNNNNN.label`` with raw SemanticKITTI ids (what
  semantic-kitti-api's ``evaluate_semantics.py`` and the semantic benchmark read), paired by
  frame number and checked like ``score`` checks MOS predictions (missing file, wrong length,
  an id SemanticKITTI does not define: one line naming the file). Imported: latency not measured.
- ``semantic-movable:weights=FILE`` runs a semantic range-image model
  (:mod:`mos4d_bench.baselines.semantic_salsanext`: a SalsaNext release folder, or one naming lmnet's
  small network): a folder, or a shipped one by name; plain ``semantic-movable`` runs the shipped
  :data:`DEFAULT_WEIGHTS` (Table I's row, lmnet's network: the two range-image baselines cost alike);
  ``mos4d-bench train semantic-movable`` trains one (:mod:`mos4d_bench.baselines.semantic_train`), and
  shipped model folders live in :data:`WEIGHTS_DIR` (``baselines/weights/``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mos4d_bench.baselines.predictions import PredictionFolder
from mos4d_bench.labels import LABEL_NAMES, MOVABLE_CLASSES, MOVING_IDS
from mos4d_bench.method import Method, SequenceInfo
from mos4d_bench.types import StepOutput
from mos4d_bench.weights import shipped_names, shipped_weights

DEFAULT_IDS = tuple(sorted({*MOVABLE_CLASSES.values(), *MOVING_IDS}))
WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"  # shipped model folders (a models file's `shipped`)
DEFAULT_WEIGHTS = WEIGHTS_DIR / "semantic_urban"  # semantic-urban, Table I's "SalsaNext (movable classes)" row


def semantic_ids_table() -> np.ndarray:
    """The raw ids a semantic prediction may hold: those SemanticKITTI's ``semantic-kitti.yaml`` defines."""
    table = np.zeros(1 << 16, dtype=bool)
    table[list(LABEL_NAMES)] = True
    return table


def movable_table(ids: tuple[int, ...]) -> np.ndarray:
    table = np.zeros(1 << 16, dtype=np.float32)
    table[list(ids)] = 1.0
    return table


def parse_ids(ids: str | int | None) -> tuple[int, ...]:
    if ids is None:
        return DEFAULT_IDS
    return tuple(sorted({int(i) for i in str(ids).split("+") if i.strip()}))


class SemanticMovableMethod(Method):
    """Moving = a movable semantic class, from imported semantic labels (``dir``) or a semantic model (``weights``).

    Args:
        dir: a semantic prediction root (holding ``sequences/XX/predictions/NNNNNN.label``, raw ids).
        weights: a SalsaNext semantic model folder (see :mod:`mos4d_bench.baselines.semantic_salsanext`), or
            a shipped one by name (default, without ``dir``: :data:`DEFAULT_WEIGHTS`).
        ids: raw semantic ids called moving, ``+``-separated; default the movable classes and moving ids.
        options: the semantic model's settings (projection, kNN), with ``weights`` only.
    """

    name = "semantic-movable"
    trainer = "mos4d_bench.baselines.semantic_train:train"

    context = 0  # one scan's classes; nothing carries over

    def __init__(self, dir: str | None = None, weights: str | None = None, ids: str | int | None = None,
                 **options: Any) -> None:
        if dir and weights:
            raise ValueError("semantic-movable: give dir=PRED (imported semantic labels, raw SemanticKITTI ids) "
                             "or weights=FOLDER (a SalsaNext semantic model), not both")
        if dir and options:
            raise ValueError(f"semantic-movable: {', '.join(sorted(options))} only apply with weights=FILE")
        self.ids = parse_ids(ids)
        self._moving = movable_table(self.ids)
        self.dir = Path(str(dir)) if dir else None
        self.model = None
        if self.dir is not None:
            if not self.dir.is_dir():
                raise ValueError(f"semantic-movable: {self.dir}: no such folder")
            self.imported, self.timed = True, False
            self._known = semantic_ids_table()
        else:
            from mos4d_bench.baselines.semantic_salsanext import SemanticSalsaNext

            self.model = SemanticSalsaNext(shipped_weights(weights, WEIGHTS_DIR, suffixes=()) if weights
                                           else DEFAULT_WEIGHTS, **options)
            if not weights:
                self.model.sources["weights"] = "default"
            self.device = self.model.device
        self._folder: PredictionFolder | None = None

    @classmethod
    def shipped(cls) -> list[str]:
        return sorted({*shipped_names(WEIGHTS_DIR, "semantic*"), *shipped_names(WEIGHTS_DIR, "salsanext*")})

    def params(self) -> dict[str, Any]:
        source = {"dir": str(self.dir)} if self.dir is not None else self.model.params()
        return {**source, "ids": "+".join(map(str, self.ids))}

    def param_sources(self) -> dict[str, str]:
        return {} if self.model is None else self.model.param_sources()

    def reset(self, info: SequenceInfo) -> None:
        if self.model is not None:
            self.model.reset(info)
        else:
            self._folder = PredictionFolder(self.dir, info.name, self.name)

    def semantic(self, observation: dict[str, Any]) -> np.ndarray:
        """The scan's raw semantic ids, (M,)."""
        points = observation["points"]
        if self.model is not None:
            return self.model.predict(points)
        return self._folder.read(int(observation["scan_index"]), len(points), None, known=self._known,
                                 expected="raw SemanticKITTI ids (10 car, 40 road, ...: learning_map_inv applied)")

    def step(self, observation: dict[str, Any]) -> StepOutput:
        return StepOutput(self._moving[np.asarray(self.semantic(observation), dtype=np.int64) & 0xFFFF])
