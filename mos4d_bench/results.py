"""Results: what runs leave behind, written atomically, summed over sequences, loaded as pandas.

A run folder holds ``summary.json`` and ``per_scan.csv``; a suite folder holds one run
folder per cell plus ``leaderboard.csv`` / ``leaderboard.md``. :func:`load` turns any of
them into a DataFrame with one row per ``summary.json``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mos4d_bench.scoring.confusion import Confusion, iou
from mos4d_bench.scoring.latency import LatencyRecorder
from mos4d_bench.scoring.records import PER_SCAN_TABLE


def to_jsonable(value: Any) -> Any:
    """Numpy scalars/arrays, Paths and non-finite floats made JSON-safe (NaN and inf become None)."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        return to_jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def write_json(path: str | Path, obj: Any) -> Path:
    """Write JSON atomically (a reader never sees half a file; a crash leaves the old one)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(to_jsonable(obj), indent=2, default=str) + "\n")
    os.replace(tmp, path)
    return path


def read_json(path: str | Path) -> dict[str, Any]:
    return json.loads(Path(path).read_text())


# ---------------------------------------------------------------------- loading


def _flatten(summary: dict[str, Any]) -> dict[str, Any]:
    row = {k: v for k, v in summary.items() if not isinstance(v, (dict, list))}
    method = summary.get("method") or {}
    row["method"] = method.get("name")
    row["params"] = json.dumps(method.get("params", {}), sort_keys=True)
    row["oracle"] = bool(method.get("oracle", False))
    row["horizon"] = method.get("horizon")
    dataset = summary.get("dataset") or {}
    for key in ("format", "sequence", "root"):
        if key in dataset:
            row[f"dataset_{key}"] = dataset[key]
    if "sequences" in summary:
        row["sequences"] = ",".join(map(str, summary["sequences"]))
    prov = summary.get("provenance") or {}
    row["git_commit"] = prov.get("git_commit")
    row["date"] = prov.get("date")
    return row


def load(path: str | Path) -> pd.DataFrame:
    """One row per ``summary.json`` at or below ``path`` (a run, a suite cell or a whole suite).

    Columns: the summary's scalar fields (``iou_final``, ``iou_online``, ``precision``, …)
    plus ``method``, ``params`` (JSON), ``oracle``, ``horizon``, dataset and provenance keys,
    and ``path`` (the summary's folder). Per-sequence summaries inside a suite cell are
    rows too; ``level`` tells them apart (``"sequence"``, ``"cell"``).
    """
    root = Path(path)
    files = [root / "summary.json"] if (root / "summary.json").is_file() else []
    files += sorted(p for p in root.rglob("summary.json") if p.parent != root)
    rows = []
    for file in files:
        row = _flatten(read_json(file))
        row["path"] = str(file.parent)
        rows.append(row)
    return pd.DataFrame(rows)




def per_scan(run_dir: str | Path) -> pd.DataFrame:
    """Every scored scan of a run folder or a suite cell, one row each, in scan order per sequence.

    A run folder holds ``per_scan.csv`` (its sequence named by ``summary.json``); a suite cell
    holds one per sequence, ``CELL/seq_XX/per_scan.csv``, taken in the cell's sequence order.

    Returns:
        Columns :data:`PER_SCAN_TABLE`: ``sequence`` (str), ``scan_index`` (frame number),
        ``n_points``, ``labeled`` (bool), TP / FP / FN of the moving class online and final, and
        ``latency_ms`` (NaN for scans stepped by no timed call). Consecutive rows of one sequence
        are consecutive scans, which is what the block bootstrap
        (:mod:`mos4d_bench.scoring.bootstrap`) resamples; :func:`sequence_lengths` gives its blocks' sequences.

    Raises:
        ValueError: the folder holds no ``per_scan.csv`` (or a table lacks a column).
    """
    root = Path(run_dir)
    if (root / "per_scan.csv").is_file():
        folders = [root]
    else:
        summary = root / "summary.json"
        order = [str(s) for s in read_json(summary).get("sequences") or []] if summary.is_file() else []
        found = {p.parent for p in root.glob("seq_*/per_scan.csv")}
        by_name = {_sequence_name(f): f for f in found}
        folders = [by_name.pop(name) for name in order if name in by_name] + sorted(by_name.values())
    if not folders:
        raise ValueError(f"{root}: no per_scan.csv (neither a run folder nor a suite cell with seq_*/per_scan.csv)")
    tables = []
    for folder in folders:
        table = pd.read_csv(folder / "per_scan.csv")
        missing = [c for c in PER_SCAN_TABLE[1:] if c not in table]
        if missing:
            raise ValueError(f"{folder / 'per_scan.csv'}: missing columns {missing}")
        table.insert(0, "sequence", _sequence_name(folder))
        tables.append(table.sort_values("scan_index", kind="stable"))
    out = pd.concat(tables, ignore_index=True)[PER_SCAN_TABLE]
    return out.astype({"sequence": str, "labeled": bool})


def _sequence_name(folder: Path) -> str:
    """The sequence a run folder scored: its summary's, else ``seq_XX``'s XX."""
    summary = folder / "summary.json"
    if summary.is_file():
        name = (read_json(summary).get("dataset") or {}).get("sequence")
        if name is not None:
            return str(name)
    if folder.name.startswith("seq_"):
        return folder.name[4:]
    raise ValueError(f"{folder}: per_scan.csv without a summary.json naming its sequence")


def sequence_lengths(table: pd.DataFrame) -> list[int]:
    """Scans per sequence, in the table's order: the ``lengths`` of
    :func:`~mos4d_bench.scoring.bootstrap.resample_weights` for a :func:`per_scan` table."""
    names = table["sequence"].tolist()
    lengths: list[int] = []
    for i, name in enumerate(names):
        if i and name == names[i - 1]:
            lengths[-1] += 1
        else:
            lengths.append(1)
    return lengths


def scan_mismatch(a: pd.DataFrame, b: pd.DataFrame) -> str | None:
    """Why two :func:`per_scan` tables were not scored on the same scans, or None when they were.

    Same scans: the same sequences and scan indices in the same order, with the same point
    count per scan (which tells apart same-named sequences of different data).
    """
    keys_a, keys_b = list(zip(a["sequence"], a["scan_index"])), list(zip(b["sequence"], b["scan_index"]))
    if keys_a != keys_b:
        only_a, only_b = sorted(set(keys_a) - set(keys_b)), sorted(set(keys_b) - set(keys_a))

        def shown(keys: list[tuple[str, int]]) -> str:
            text = ", ".join(f"{s}/{i}" for s, i in keys[:3])
            return text + (f" and {len(keys) - 3} more" if len(keys) > 3 else "")

        if not only_a and not only_b:
            return "the same scans in a different order"
        parts = [f"{len(only_a)} scans only in the first ({shown(only_a)})" if only_a else "",
                 f"{len(only_b)} scans only in the second ({shown(only_b)})" if only_b else ""]
        return "; ".join(p for p in parts if p)
    differ = np.flatnonzero(a["n_points"].to_numpy() != b["n_points"].to_numpy())
    if len(differ):
        k = differ[0]
        return (f"{len(differ)} scans differ in point count (sequence {a['sequence'].iloc[k]} scan "
                f"{a['scan_index'].iloc[k]}: {a['n_points'].iloc[k]} vs {b['n_points'].iloc[k]} points)")
    return None


# ---------------------------------------------------------------------- aggregation


def _merge_breakdowns(parts: list[dict[str, list[dict[str, Any]]]]) -> dict[str, list[dict[str, Any]]]:
    merged: dict[str, dict[str, list[int]]] = {}
    for part in parts:
        for name, bins in part.items():
            table = merged.setdefault(name, {})
            for b in bins:
                counts = table.setdefault(b["bin"], [0, 0, 0])
                counts[0] += b["tp"]
                counts[1] += b["fp"]
                counts[2] += b["fn"]
    return {name: [{"bin": label, "tp": tp, "fp": fp, "fn": fn, "iou": iou(tp, fp, fn, empty=None)}
                   for label, (tp, fp, fn) in table.items()] for name, table in merged.items()}


def aggregate(summaries: list[dict[str, Any]], per_scan_csvs: list[Path] | None = None) -> dict[str, Any]:
    """One summary over several sequences: counts summed (IoU over all their scans, as evaluate_mos
    accumulates a split), latency percentiles from every scan's time, peak memory the maximum."""
    modes = {}
    for mode in ("online", "final"):
        total = Confusion()
        for s in summaries:
            total.add(Confusion(s[mode]["tp"], s[mode]["fp"], s[mode]["fn"]))
        breakdowns = [s[mode].get("breakdown", {}) for s in summaries]
        modes[mode] = {**total.as_dict(), "breakdown": _merge_breakdowns(breakdowns)}
    latency = LatencyRecorder()
    for path in per_scan_csvs or []:
        times = pd.read_csv(path)["latency_ms"].dropna()
        for ms in times:
            latency.add(ms / 1e3)
    peaks_gpu = [s["peak_gpu_mb"] for s in summaries if s.get("peak_gpu_mb") is not None]
    final = modes["final"]
    n_labeled = sum(s.get("n_labeled_scans", 0) for s in summaries)

    def known(value: float) -> float | None:  # no labelled scan: no IoU, rather than an IoU of 0
        return value if n_labeled else None

    return {
        "iou_online": known(modes["online"]["iou"]),
        "iou_final": known(final["iou"]),
        "precision": known(final["precision"]),
        "recall": known(final["recall"]),
        "f1": known(final["f1"]),
        "tp": final["tp"], "fp": final["fp"], "fn": final["fn"],
        **latency.summary(),
        "latency_measured": all(s.get("latency_measured", True) for s in summaries),
        "n_scans": sum(s["n_scans"] for s in summaries),
        "n_labeled_scans": n_labeled,
        "peak_rss_mb": max(s["peak_rss_mb"] for s in summaries),
        "peak_gpu_mb": max(peaks_gpu) if peaks_gpu else None,
        "wall_s": sum(s.get("wall_s", 0.0) for s in summaries),
        "online": modes["online"], "final": final,
        "evaluation": summaries[0]["evaluation"],
        "method": summaries[0]["method"],
        "datasets": [s["dataset"] for s in summaries],
        "sequences": [s["dataset"].get("sequence") for s in summaries],
    }
