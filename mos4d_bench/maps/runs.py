"""A ``run --export-predictions`` folder read back: its sequence reopened as the run opened it, its final labels.

``summary.json`` records the data root, format, sequence, frame range and pose source
(``summary["dataset"]``, the sequence's provenance); ``predictions/sequences/NAME/predictions/
NNNNNN.label`` holds each scan's final labels in the official export (int32, 9 static, 251 moving,
one value per point of the source file). A suite's ``seq_XX`` folders are such folders too.
"""

from __future__ import annotations

import inspect
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mos4d_bench.datasets import Sequence, dataset_class, open_sequence
from mos4d_bench.scoring.official import read_prediction
from mos4d_bench.types import EXPORT_MOVING, EXPORT_STATIC, Scan

# Reader options a run's provenance records under the constructor's own name (a bag's topic, ...).
READER_OPTIONS = ("topic", "version", "split", "scan_period")

_EXPORTED = np.zeros(1 << 16, bool)
_EXPORTED[[EXPORT_STATIC, EXPORT_MOVING]] = True


def pose_argument(record: Any) -> str:
    """The ``poses=`` that gives a sequence the pose source its provenance records."""
    if not isinstance(record, dict):
        return "file"
    source = record.get("source", "file")
    if source == "path":
        return str(record["file"])
    return str(source)


def reopen(dataset: dict[str, Any]) -> Sequence:
    """Open the sequence a run's ``summary["dataset"]`` describes: same root, format, frames, pose source."""
    missing = [k for k in ("root", "format", "sequence", "frames") if dataset.get(k) in (None, "", [])]
    if missing:
        raise ValueError(f"the run's dataset record lacks {', '.join(missing)}")
    cls = dataset_class(dataset["format"])
    accepted = inspect.signature(cls).parameters
    options = {k: dataset[k] for k in READER_OPTIONS if k in accepted and dataset.get(k) is not None}
    start, stop = dataset["frames"]
    seq = open_sequence(dataset["root"], dataset["sequence"], format=dataset["format"], frames=(start, stop),
                        poses=pose_argument(dataset.get("pose_source")), **options)
    if len(seq) != int(dataset.get("n_scans", len(seq))):
        raise ValueError(f"{dataset['root']}: sequence {dataset['sequence']} frames {start}:{stop} now has "
                         f"{len(seq)} scans, the run had {dataset['n_scans']}")
    return seq


@dataclass
class RunFolder:
    """A finished run with exported predictions: its summary, reopened sequence and prediction folder."""

    path: Path
    summary: dict[str, Any]
    sequence: Sequence
    predictions: Path

    @property
    def method(self) -> str:
        return str((self.summary.get("method") or {}).get("name") or "method")

    def moving(self, scan: Scan) -> np.ndarray:
        """The run's final labels of ``scan`` (True moving), one per point the reader kept."""
        path = self.predictions / f"{int(scan.index):06d}.label"
        if not path.is_file():
            raise ValueError(f"{self.path}: no prediction for frame {int(scan.index):06d} ({path})")
        values = read_prediction(path, int(scan.n_source), f"scan {int(scan.index):06d} has {scan.n_source} points",
                                 known=_EXPORTED, expected=f"{EXPORT_STATIC} static, {EXPORT_MOVING} moving")
        if scan.source_index is not None:
            values = values[scan.source_index]
        return values == EXPORT_MOVING


def open_run(folder: str | Path) -> RunFolder:
    """Read a run folder; anything that is not a finished run with exported predictions is a ValueError naming it."""
    path = Path(folder)
    if not path.is_dir():
        raise ValueError(f"{path}: no such folder (expected a `mos4d-bench run ... --export-predictions` folder)")
    summary_path = path / "summary.json"
    if not summary_path.is_file():
        failed = " (it holds error.json: the run failed)" if (path / "error.json").is_file() else ""
        raise ValueError(f"{path}: no summary.json: not a finished `mos4d-bench run` folder{failed}")
    try:
        summary = json.loads(summary_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{summary_path}: not JSON ({exc})") from None
    if not isinstance(summary, dict):
        raise ValueError(f"{summary_path}: not a run summary")
    if summary.get("level") == "cell":
        raise ValueError(f"{path}: a suite cell sums several sequences; give one of its seq_* folders")
    dataset = summary.get("dataset")
    if not isinstance(dataset, dict) or summary.get("status", "ok") != "ok":
        raise ValueError(f"{summary_path}: not the summary of a finished run (no dataset record)")
    predictions = path / "predictions"
    if not predictions.is_dir():
        raise ValueError(f"{path}: no predictions/ folder (run the method with --export-predictions)")
    sequence = reopen(dataset)
    folder_of_labels = predictions / "sequences" / sequence.name / "predictions"
    if not folder_of_labels.is_dir():
        raise ValueError(f"{path}: no predictions/sequences/{sequence.name}/predictions/ folder")
    missing = [f for f in sequence.frames if not (folder_of_labels / f"{int(f):06d}.label").is_file()]
    if missing:
        shown = ", ".join(f"{int(f):06d}" for f in missing[:3]) + (" ..." if len(missing) > 3 else "")
        raise ValueError(f"{path}: no prediction for frame {shown} ({len(missing)} of {len(sequence)} scans; "
                         f"in {folder_of_labels})")
    if not sequence.has_poses:
        raise ValueError(f"{path}: the run's sequence has no poses (pose source: identity); a map needs them")
    return RunFolder(path, summary, sequence, folder_of_labels)
