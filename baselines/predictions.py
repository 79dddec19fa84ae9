"""``predictions``: an official-format prediction folder replayed through the env (imported results).

Any system that writes ``PRED/sequences/XX/predictions/NNNNNN.label`` (as the SemanticKITTI
benchmark and every MOS repository do) is scored exactly like the built-in methods, with the
same breakdowns, in suites and on the leaderboard: each step returns that scan's stored labels,
paired by frame number (the observation's ``scan_index``). ``revised=DIR2`` names a second folder
with the system's receding (final) labels; the first then gives the online ones.

Files are read as ``score`` reads them (:func:`mos4d_bench.scoring.official.read_prediction`):
int32, lower 16 bits, remapped by the official rule (SemanticKITTI's ``learning_map``: 251-259
moving; Apollo: > 250 moving). A missing file, a wrong length or an id the rule does not name is
one line naming the file. The labels were computed elsewhere, so the method is not timed: its
latency is reported as not measured, never as the time it takes to read a file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mos4d_bench.datasets.kitti_io import DatasetError, frame_numbers
from mos4d_bench.method import Method, SequenceInfo
from mos4d_bench.scoring.official import MOVING_CLASS, read_prediction, remap_table
from mos4d_bench.types import StepOutput


def official_rule(info: SequenceInfo, format: str | None = None) -> str:
    """The official label rule of the sequence's format: ``apollo`` for Apollo, else ``semantickitti``."""
    return "apollo" if (format or info.provenance.get("format")) == "apollo" else "semantickitti"


class PredictionFolder:
    """One sequence's ``ROOT/sequences/XX/predictions/`` files, read and checked by frame number."""

    def __init__(self, root: Path, sequence: str, method: str) -> None:
        names = [sequence] + ([f"{int(sequence):02d}"] if str(sequence).isdigit() else [])
        folders = [root / "sequences" / n / "predictions" for n in names]
        self.folder = next((f for f in folders if f.is_dir()), folders[0])
        self.files = frame_numbers(self.folder, ".label")
        if not self.files:
            raise DatasetError(f"{method}: {self.folder}: no NNNNNN.label prediction files")

    def read(self, frame: int, n_points: int, rule: str | None, **check: Any) -> np.ndarray:
        """The frame's ids (lower 16 bits); ``rule`` (or ``known=``) also refuses ids it does not name."""
        path = self.files.get(int(frame))
        if path is None:
            raise DatasetError(f"{self.folder}: no prediction for frame {int(frame):06d}")
        return read_prediction(path, n_points, f"scan {int(frame):06d} has {n_points} points", rule, **check)


class PredictionsMethod(Method):
    """Replays stored official-format predictions (``PRED/sequences/XX/predictions/NNNNNN.label``).

    Args:
        dir: the prediction root (holding ``sequences/``); its labels are the online ones, and
            the final ones too unless ``revised`` is given.
        revised: a second root with the final (receding) labels of the same scans; the method then
            declares a horizon of 1 and revises each scan with them one step later.
        format: the label rule, ``semantickitti`` or ``apollo``; default: the sequence's format.
    """

    name = "predictions"
    timed = False
    imported = True

    context = 0  # each scan's labels are read from its own files

    def __init__(self, dir: str | None = None, revised: str | None = None, format: str | None = None) -> None:
        if not dir:
            raise ValueError("predictions: needs dir=PRED, the folder holding sequences/XX/predictions/NNNNNN.label")
        if format not in (None, "semantickitti", "apollo"):
            raise ValueError(f"predictions: format must be semantickitti or apollo, got {format!r}")
        self.dir = Path(str(dir))
        self.revised = Path(str(revised)) if revised else None
        for root in filter(None, (self.dir, self.revised)):
            if not root.is_dir():
                raise ValueError(f"predictions: {root}: no such folder")
        self.format = format
        self.horizon = 1 if self.revised else 0
        self._online: PredictionFolder | None = None
        self._final: PredictionFolder | None = None
        self._previous: tuple[int, int] | None = None

    def params(self) -> dict[str, Any]:
        return {"dir": str(self.dir), "revised": None if self.revised is None else str(self.revised),
                "format": self.format}

    def reset(self, info: SequenceInfo) -> None:
        self.rule = official_rule(info, self.format)
        self._moving = remap_table(self.rule) == MOVING_CLASS
        self._online = PredictionFolder(self.dir, info.name, self.name)
        self._final = PredictionFolder(self.revised, info.name, self.name) if self.revised else None
        self._previous = None

    def _scores(self, folder: PredictionFolder, frame: int, n_points: int) -> np.ndarray:
        return self._moving[folder.read(frame, n_points, self.rule)].astype(np.float32)

    def step(self, observation: dict[str, Any]) -> StepOutput:
        frame, n_points = int(observation["scan_index"]), len(observation["points"])
        scores = self._scores(self._online, frame, n_points)
        revisions = self.flush()
        if self._final is not None:
            self._previous = (frame, n_points)
        return StepOutput(scores, revisions)

    def flush(self) -> dict[int, np.ndarray]:
        """The final labels of the scan stepped last (with ``revised``), as it leaves the horizon."""
        if self._final is None or self._previous is None:
            return {}
        frame, n_points = self._previous
        self._previous = None
        return {frame: self._scores(self._final, frame, n_points)}
