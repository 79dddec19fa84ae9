"""Warm starts and schedules shared by the trainers: the weights a run starts from, its step decay,
and when its validation curve has flattened (the trainers import it; the methods do not need it).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from mos4d_bench.provenance import file_sha256
from mos4d_bench.weights import shipped_weights


def resolve_init(init: str | Path, weights_dir: Path) -> Path:
    """The weights file named by ``init``: a path, or a shipped model of ``weights_dir`` by name or stem."""
    path = Path(shipped_weights(init, weights_dir))
    if not path.is_file():
        raise FileNotFoundError(f"init: weights file {path} not found")
    return path.resolve()


def init_record(path: Path | None, weights_dir: Path) -> dict[str, str] | None:
    """Which weights a fine-tuned model started from (path and sha256), for its model card.

    The path is one another machine can use: a shipped file by its name (what ``init=``
    accepts), a file under the working directory relative to it; the sha256 says which.
    """
    if path is None:
        return None
    path = Path(path).resolve()
    shown = str(path)
    if path.parent == weights_dir.resolve() or path.parent.parent == weights_dir.resolve():
        shown = path.name  # shipped: flat, or in the zoo's folder of its own
    elif path.is_relative_to(Path.cwd().resolve()):
        shown = path.relative_to(Path.cwd().resolve()).as_posix()
    return {"path": shown, "sha256": file_sha256(path)}


def learning_rate(lr: float, lr_drop: int | None, epoch: int) -> float:
    """The learning rate of the epoch after ``epoch`` finished ones: ``lr``, a tenth of it from epoch
    ``lr_drop`` on (a step decay; it follows the epoch, so a resumed run keeps it)."""
    return float(lr) * (0.1 if lr_drop is not None and epoch >= int(lr_drop) else 1.0)


def has_plateaued(scores: Sequence[float], plateau: float | None, min_epochs: int) -> bool:
    """True when no validation score of the last ``plateau`` fraction of the epochs beat the best before
    them (and at least ``min_epochs`` ran): the curve has flattened."""
    if not plateau or len(scores) < int(min_epochs):
        return False
    recent = max(1, int(round(len(scores) * float(plateau))))
    return max(scores[-recent:]) <= max(scores[:-recent])
