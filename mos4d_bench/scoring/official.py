"""Scoring official-format prediction folders exactly as semantic-kitti-api's ``evaluate_mos.py``.

The rules of that script with its ``config/semantic-kitti-mos.yaml``:

- labels and predictions are read as int32 and their lower 16 bits remapped by the
  config's ``learning_map``: 0 and 1 -> 0 (unlabeled, ignored), the listed static ids
  (9, 10, 11, …, 99) -> 1 (static), 251–259 -> 2 (moving); any other id -> 0, because
  the script's lookup table is zero-initialised;
- a point counts where its remapped label is not 0; it is a TP when label and
  prediction are both moving, an FP when only the prediction is, an FN when only the
  label is; counts are summed over every scan of every sequence;
- IoU_moving = TP / (TP + FP + FN), 0 when the union is empty.

Unlike the script, files are paired by frame number, and a missing, extra or
wrong-length prediction is an error instead of a silent shift of every later pair.
Apollo (``format="apollo"``) uses its LiDAR-MOS rule instead: nothing ignored, ids > 250 moving.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mos4d_bench.datasets.base import resolve_frames
from mos4d_bench.datasets.kitti_io import DatasetError, frame_numbers
from mos4d_bench.datasets.semantickitti import sequence_name
from mos4d_bench.labels import MOS_STATIC_IDS
from mos4d_bench.labels import MOVING_IDS as MOS_MOVING_IDS
from mos4d_bench.scoring.confusion import iou

# semantic-kitti-mos.yaml's learning_map: MOS_STATIC_IDS -> static, 0/1 unlabeled, MOS_MOVING_IDS (251..259) moving.
UNLABELED, STATIC_CLASS, MOVING_CLASS = 0, 1, 2


def remap_table(format: str = "semantickitti") -> np.ndarray:
    """A 65536-entry table from raw semantic id to 0 ignored / 1 static / 2 moving."""
    table = np.zeros(1 << 16, dtype=np.uint8)
    if format == "semantickitti":
        table[list(MOS_STATIC_IDS)] = STATIC_CLASS
        table[list(MOS_MOVING_IDS)] = MOVING_CLASS
    elif format == "apollo":
        table[:] = STATIC_CLASS
        table[251:] = MOVING_CLASS
    else:
        raise ValueError(f"official scoring knows the formats semantickitti and apollo, not {format!r}")
    return table


def _read_lower16(path: Path) -> np.ndarray:
    size = path.stat().st_size
    if size % 4:
        raise DatasetError(f"{path}: size {size} bytes is not a multiple of 4 (one int32 per point)")
    return (np.fromfile(path, dtype=np.int32) & 0xFFFF).astype(np.int64)


def known_ids(format: str = "semantickitti") -> np.ndarray:
    """A 65536-entry bool table of the ids a prediction file may hold: those the format's rule names.

    SemanticKITTI: 0 and 1 (unlabeled), the static ids and 251-259 (the ``learning_map``'s keys);
    any other id is one the official script would silently read as unlabeled. Apollo: every id.
    """
    table = remap_table(format) != UNLABELED
    table[[0, 1]] = True
    return table


def read_prediction(path: Path, n_points: int, against: str, format: str | None = None,
                    known: np.ndarray | None = None, expected: str = "e.g. 9 static, 251 moving") -> np.ndarray:
    """One official-format file's ids (lower 16 bits), checked; every problem is a :class:`DatasetError` naming it.

    Args:
        path: ``NNNNNN.label`` (int32 per point).
        n_points: how many values it must hold.
        against: what fixed ``n_points``, for the message (``"000003.label has 120 labels"``).
        format: also refuse ids the format's rule does not name (:func:`known_ids`); None accepts any.
        known: a 65536-entry bool table of the accepted ids instead (e.g. semantic class ids).
        expected: what the accepted ids are, for the message.
    """
    values = _read_lower16(Path(path))
    if len(values) != n_points:
        raise DatasetError(f"{path}: holds {len(values)} predictions but {against}")
    if known is None and format is not None:
        known = known_ids(format)
    if known is not None and len(values):
        ok = known[values]
        if not ok.all():
            first = int(np.flatnonzero(~ok)[0])
            what = f"{format} label ids" if format else "known label ids"
            raise DatasetError(f"{path}: {int(np.count_nonzero(~ok))} values are no {what} "
                               f"(first at point {first}: {int(values[first])}; expected {expected})")
    return values


def count_scan(label_class: np.ndarray, pred_class: np.ndarray) -> tuple[int, int, int]:
    """(TP, FP, FN) of the moving class for remapped labels and predictions of one scan."""
    counted = label_class != UNLABELED
    truth = label_class == MOVING_CLASS
    pred = (pred_class == MOVING_CLASS) & counted
    tp = int(np.count_nonzero(truth & pred))
    return tp, int(np.count_nonzero(pred)) - tp, int(np.count_nonzero(truth)) - tp


def score_sequence(data_root: str | Path, pred_root: str | Path, sequence: str, format: str = "semantickitti",
                   frames: Any = None) -> dict[str, Any]:
    """Score one sequence's ``predictions/`` against its ``labels/``; raises :class:`DatasetError` on any mismatch.

    ``frames`` (a ``(start, stop)`` pair, stop exclusive, or a slice) scores only those frames,
    e.g. the range a ``run --frames a:b --export-predictions`` wrote.
    """
    name = sequence_name(data_root, sequence)
    label_dir = Path(data_root) / "sequences" / name / "labels"
    pred_dir = Path(pred_root) / "sequences" / name / "predictions"
    labels = frame_numbers(label_dir, ".label")
    preds = frame_numbers(pred_dir, ".label")
    if not labels:
        raise DatasetError(f"{label_dir}: no NNNNNN.label ground-truth files")
    if frames is not None:
        chosen = set(resolve_frames(sorted(labels), frames, label_dir))
        labels = {f: p for f, p in labels.items() if f in chosen}
        preds = {f: p for f, p in preds.items() if f in chosen}
    if not preds:
        raise DatasetError(f"{pred_dir}: no NNNNNN.label prediction files")
    missing = sorted(set(labels) - set(preds))
    extra = sorted(set(preds) - set(labels))
    if missing:
        raise DatasetError(f"{pred_dir}: no prediction for frame {missing[0]:06d}"
                           + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
    if extra:
        raise DatasetError(f"{pred_dir}: prediction {extra[0]:06d}.label has no ground truth"
                           + (f" (and {len(extra) - 1} more)" if len(extra) > 1 else ""))
    table = remap_table(format)
    tp = fp = fn = 0
    for frame, label_path in labels.items():
        label = _read_lower16(label_path)
        pred = read_prediction(preds[frame], len(label), f"{label_path} has {len(label)} labels")
        t, f, n = count_scan(table[label], table[pred])
        tp, fp, fn = tp + t, fp + f, fn + n
    return {"sequence": name, "n_scans": len(labels), "tp": tp, "fp": fp, "fn": fn, "iou": iou(tp, fp, fn)}


def score_predictions(data_root: str | Path, pred_root: str | Path, sequences: list[str], format: str = "semantickitti",
                      frames: Any = None) -> dict[str, Any]:
    """Per-sequence and total TP / FP / FN / IoU; the total is accumulated over all scans, as the script does."""
    per_sequence = [score_sequence(data_root, pred_root, s, format, frames) for s in sequences]
    tp, fp, fn = (sum(s[k] for s in per_sequence) for k in ("tp", "fp", "fn"))
    return {"iou": iou(tp, fp, fn), "tp": tp, "fp": fp, "fn": fn,
            "n_scans": sum(s["n_scans"] for s in per_sequence), "sequences": per_sequence, "format": format}
