"""A suite's own table: cells ranked by final IoU, written as ``leaderboard.csv`` / ``.md``.

``mos4d-bench suite`` writes these into its output folder; the project's ``leaderboard/``
(:mod:`mos4d_bench.report`) is built from them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from mos4d_bench.suites.spec import Sweep
from mos4d_bench.viz.plots import sweep_plot

# Leaderboard columns, in order; missing ones are left out.
LEADERBOARD_COLUMNS = [
    "rank", "cell", "method", "params", "oracle", "imported", "iou_final", "iou_final_lo", "iou_final_hi", "iou_online",
    "iou_online_lo", "iou_online_hi", "fp_static_share", "fp_static_share_lo", "fp_static_share_hi",
    "fp_static_share_online", "fp_static_share_online_lo", "fp_static_share_online_hi", "precision", "recall", "f1",
    "latency_ms_p50", "latency_ms_p99", "hz", "cpu_ms_mean", "peak_rss_mb", "n_scans", "pose_source", "status", "error",
]


def leaderboard(rows: list[dict[str, Any]], by: str = "iou_final") -> pd.DataFrame:
    """Rows sorted by final IoU, or the column ``by`` (failed cells last), ranked, oracle rows marked."""
    df = pd.DataFrame(rows)
    if df.empty:
        return df
    for col in (by, "iou_final", "oracle", "status"):
        if col not in df:
            df[col] = None
    df["oracle"] = df["oracle"].fillna(False).astype(bool)
    df["imported"] = df["imported"].fillna(False).astype(bool) if "imported" in df else False
    ok = df["status"].fillna("ok") == "ok"
    df = pd.concat([df[ok].sort_values(by, ascending=False, kind="stable"), df[~ok]], ignore_index=True)
    df.insert(0, "rank", range(1, len(df) + 1))
    return df[[c for c in LEADERBOARD_COLUMNS if c in df] + [c for c in df if c not in LEADERBOARD_COLUMNS]]


def _cell_text(value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, float):
        return f"{value:.4f}" if abs(value) < 10 else f"{value:.1f}"
    return str(value).replace("|", "\\|").replace("\n", " ")


# Figures the runner measures while a method steps: an imported row (``timed`` False) has none.
MEASURED = ("latency_ms_p50", "latency_ms_p99", "latency_ms_mean", "latency_ms_p90", "latency_ms_max", "hz",
            "cpu_ms_p50", "cpu_ms_mean")
FLAGS = ("oracle", "imported", "timed")  # shown as marks, not as columns


def flag(row: Any, key: str, default: bool = False) -> bool:
    """A row's bool flag; missing or NaN (a table without it) is ``default``."""
    value = row.get(key, default)
    return default if value is None or (isinstance(value, float) and math.isnan(value)) else bool(value)


def to_markdown(df: pd.DataFrame, columns: list[str] | None = None) -> str:
    """A GitHub-flavoured table; oracle rows are named ``NAME (oracle)``, imported ones ``NAME (imported)``
    (their latency ``not measured``), each footnoted."""
    columns = [c for c in (columns or LEADERBOARD_COLUMNS) if c in df and c not in FLAGS]
    lines = ["| " + " | ".join(columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    for _, row in df.iterrows():
        cells = []
        for col in columns:
            text = _cell_text(row[col])
            if col == "method" and flag(row, "oracle"):
                text += " (oracle)"
            if col == "method" and flag(row, "imported"):
                text += " (imported)"
            if col in MEASURED and not flag(row, "timed", True) and not text:
                text = "not measured"
            if col == "error" and len(text) > 80:
                text = text[:77] + "..."
            cells.append(text)
        lines.append("| " + " | ".join(cells) + " |")
    if "oracle" in df and df["oracle"].any():
        lines.append("")
        lines.append("(oracle): reads the ground truth; an upper bound, not a method.")
    if "imported" in df and df["imported"].fillna(False).astype(bool).any():
        lines.append("")
        lines.append("(imported): labels computed outside this harness, replayed from their files and scored like "
                     "every row; latency not measured.")
    return "\n".join(lines) + "\n"


def write_leaderboard(df: pd.DataFrame, out: str | Path, title: str | None = None) -> tuple[Path, Path]:
    """``leaderboard.csv`` and ``leaderboard.md`` in ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path, md_path = out / "leaderboard.csv", out / "leaderboard.md"
    df.to_csv(csv_path, index=False)
    md_path.write_text((f"# {title}\n\n" if title else "") + to_markdown(df))
    return csv_path, md_path


def with_params(board: pd.DataFrame, settings: Sequence[str] = ()) -> pd.DataFrame:
    """The board with each cell's parameters as ``param.KEY`` columns; for the keys in ``settings``,
    a cell that does not set one gets the value it ran at (its ``settings`` column: e.g. the window
    N and dt that mos4d reads from its weights), so a sweep over models can be grouped by them."""
    board = board.copy()
    params = [json.loads(p) if isinstance(p, str) and p else {} for p in board.get("params", [])]
    params = [{**{k: r[k] for k in settings if k in r}, **p} for p, r in zip(params, ran_settings(board))]
    for key in sorted({k for p in params for k in p}):
        board[f"param.{key}"] = [p.get(key) for p in params]
    return board


def ran_settings(board: pd.DataFrame) -> list[dict[str, Any]]:
    """Each row's ``settings`` column (the numeric settings its cell ran at) as a dict; ``{}`` where absent."""
    return [json.loads(s) if isinstance(s, str) and s else {} for s in board.get("settings", [None] * len(board))]


def sweep_keys(sweep: Sweep | None) -> list[str]:
    """The parameters a ``[report] sweep`` plots: its ``x`` and its ``series``."""
    return sweep.keys if sweep else []


def draw_sweep(board: pd.DataFrame, sweep: Sweep, path: Path, title: str) -> Path | None:
    """The figure of a ``[report] sweep`` (the paper's Fig. 4): ``y`` against ``x``, one line per
    combination of ``series``, each cell at the settings it ran at where its params do not name them."""
    return sweep_plot(with_params(board, settings=sweep.keys), x=f"param.{sweep.x}", y=sweep.y,
                      series=[f"param.{k}" for k in sweep.series], path=path, title=title, xlabel=sweep.xlabel,
                      ylabel=sweep.ylabel)
