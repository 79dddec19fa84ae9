"""Models a suite needs: ``[train.NAME]`` sections, ``{train.NAME}`` references, training what is missing.

A suite names the command that makes each model it uses (a :class:`~mos4d_bench.suites.spec.ModelSpec`,
its ``[train.NAME]`` section: ``docs/suite-schema.md``), so that it runs from nothing to a table
(``mos4d-bench suite FILE --train-missing``).

``{train.NAME}`` in a method's ``params``, ``grid`` or ``optional_params`` becomes the weights file,
first found of:

1. ``OUT/best.pt`` of a finished run (its model card ``OUT/best.json`` says ``finished``), unless
   the ``shipped`` weights were made from that very file (the shipped card's
   ``shipped.source_sha256``, written by :mod:`mos4d_bench.training.ship`): then the shipped
   weights, which are what a clone scores with (the run folder left behind after shipping would
   otherwise give this checkout's cells other weights, float32 instead of float16, than a clone's);
2. the ``shipped`` weights;
3. ``OUT/best.pt`` of an unfinished run (a warning says so);
4. ``OUT/best.pt`` although absent: such a cell fails with the command to run, unless the suite
   runs with ``--train-missing`` (:func:`train_missing`), which runs it first (resuming).

``{out}`` becomes the suite's output folder (e.g. a cache shared by the cells of a sweep).
Every cell that uses a model records it in its ``models`` (weights, source, sha256 and
the command), so a cell is run again when its weights change.
"""

from __future__ import annotations

import copy
import json
import re
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mos4d_bench.method import method_class
from mos4d_bench.provenance import file_sha256
from mos4d_bench.suites.spec import REF, Cell, ModelSpec, Suite, referenced
from mos4d_bench.training import TrainConfig, trainer
from mos4d_bench.training.ship import shipped_source_sha256
from mos4d_bench.weights import zoo_path

OUT_REF = "{out}"


class ModelError(ValueError):
    """A ``[train]`` section or a ``{train.NAME}`` reference that cannot be used."""


@dataclass
class ModelStatus:
    """Where a suite's model stands: its weights file and how it was found."""

    name: str
    weights: Path
    source: str  # "trained" | "shipped" | "partial" | "missing"
    command: str

    @property
    def usable(self) -> bool:
        return self.source != "missing"

    def record(self) -> dict[str, Any]:
        """What a cell records about the model (the sha256 makes resume notice new weights)."""
        return {"weights": str(self.weights), "source": self.source, "command": self.command,
                "sha256": weights_sha256(self.weights)}


def weights_sha256(path: Path) -> str | None:
    """sha256 of a weights file, or of every file of a model folder (a SalsaNext folder); None when absent."""
    if path.is_file():
        return file_sha256(path)
    if path.is_dir():
        from mos4d_bench.suites.identity import folder_sha256

        return folder_sha256(path)
    return None


def present(path: Path) -> bool:
    """A weights file, or a model folder holding files."""
    return path.is_file() or (path.is_dir() and any(p.is_file() for p in path.iterdir()))


def train_config(model: ModelSpec, resume: bool = False) -> TrainConfig:
    """The :class:`~mos4d_bench.training.TrainConfig` of a ``[train.NAME]`` section."""
    return TrainConfig(method=model.method, data=Path(model.data), train=list(model.train), val=list(model.val),
                       out=Path(model.out), seed=model.seed, resume=resume, epochs=model.epochs, format=model.format,
                       params=dict(model.params), poses=model.poses)


def command(model: ModelSpec) -> str:
    """The ``mos4d-bench train ...`` command line of a section."""
    return train_config(model).command()


def _shipped_path(model: ModelSpec) -> Path | None:
    if not model.shipped:
        return None
    path = Path(model.shipped).expanduser()
    if path.is_absolute():
        return path
    if len(path.parts) == 1:  # a file name: look in the method's weights folder
        try:
            weights_dir = getattr(sys.modules[method_class(model.method).__module__], "WEIGHTS_DIR", None)
        except (ValueError, ImportError):
            weights_dir = None
        if weights_dir is not None:  # the zoo's DIR/NAME/NAME.pt, or where a file not yet shipped would go
            return zoo_path(Path(weights_dir), path.name) or Path(weights_dir) / path.stem / path.name
    return path.resolve()


def _finished(out: Path) -> bool:
    try:
        return bool(json.loads((out / "best.json").read_text()).get("finished"))
    except (OSError, ValueError):
        return False


def model_of(suite: Suite, name: str) -> ModelSpec:
    """The suite's ``[train.NAME]`` section."""
    if name not in suite.train:
        raise ModelError(f"{suite.path}: no [train.{name}] section")
    return suite.train[name]


def model_status(model: ModelSpec) -> ModelStatus:
    """Find the weights of a ``[train.NAME]`` model (see the module docstring for the order)."""
    name = model.name
    out = Path(model.out).expanduser().resolve()
    best = out / "best.pt"
    shipped = _shipped_path(model)
    cmd = command(model)
    shipped_present = shipped is not None and present(shipped)
    if best.is_file() and _finished(out):
        if shipped_present and shipped_source_sha256(shipped) == file_sha256(best):
            return ModelStatus(name, shipped, "shipped", cmd)  # this run is the one that was shipped
        return ModelStatus(name, best, "trained", cmd)
    if shipped_present:
        return ModelStatus(name, shipped, "shipped", cmd)
    if best.is_file():
        return ModelStatus(name, best, "partial", cmd)
    return ModelStatus(name, best, "missing", cmd)


def substitute(value: Any, suite: Suite, out: Path, used: dict[str, ModelStatus]) -> Any:
    """``value`` with ``{train.NAME}`` and ``{out}`` replaced; models used are added to ``used``."""
    if isinstance(value, dict):
        return {k: substitute(v, suite, out, used) for k, v in value.items()}
    if isinstance(value, list):
        return [substitute(v, suite, out, used) for v in value]
    if not isinstance(value, str):
        return copy.deepcopy(value)

    def weights(match: re.Match) -> str:
        name = match.group(1)
        if name not in used:
            used[name] = model_status(model_of(suite, name))
            if used[name].source == "partial":
                warnings.warn(f"model {name!r}: {used[name].weights} comes from an unfinished training run",
                              stacklevel=2)
        return str(used[name].weights)

    return REF.sub(weights, value).replace(OUT_REF, str(out))


def missing_models(cell: Cell) -> list[str]:
    """Messages for the models a cell uses whose weights are (still) absent."""
    return [f"model {name!r}: weights {shown_path(m['weights'])} not found; train them with `{m['command']}` "
            "(or run the suite with --train-missing)"
            for name, m in cell.models.items() if not present(Path(m["weights"]))]


def shown_path(path: str | Path) -> str:
    """A path relative to the working directory when it lies inside it (tables travel between checkouts)."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def train_missing(suite: Suite, names: list[str] | None = None, include_partial: bool = True,
                  echo: Callable[[str], None] = print) -> list[ModelStatus]:
    """Run the training command of every referenced model that has no usable weights.

    Unfinished runs continue from their ``last.pt`` (``--resume``); a model whose training
    returns unfinished (a trainer's ``budget_s``) is trained again until it finishes.

    Returns:
        The statuses after training, one per model.
    """
    statuses = []
    for name in names if names is not None else referenced(suite.methods):
        model = model_of(suite, name)
        status = model_status(model)
        todo = status.source == "missing" or (include_partial and status.source == "partial")
        while todo:
            echo(f"training {name}: {status.command}")
            card = trainer(model.method)(train_config(model, resume=True))
            status = model_status(model)
            todo = not card.get("finished", True) or status.source == "missing"
            if status.source == "missing" and card.get("finished", True):
                raise ModelError(f"training {name} finished without writing {status.weights}")
        statuses.append(status)
    return statuses
