"""Golden values: a suite's per-cell scores compared with committed ones, within stated tolerances.

CI runs ``suites/ci-smoke-v1.toml`` on the tiny synthetic world (``.ci/smoke.py``) and compares
every cell with ``tests/golden/smoke.json``::

    {
      "suite": "suites/ci-smoke-v1.toml", "suite_version": 1, "world_version": 3,
      "data_sha256": "...",                       # the scans and labels the suite read
      "metrics": ["iou_final", "iou_online", "precision", "recall"],
      "counts": ["tp", "fp", "fn", "n_scans"],
      "tolerance": {"default": {"abs": 1e-06, "counts_rel": 0.0}, "sceneflow": {...}},   # by cell or method
      "cells": {"static": {"method": "static", "iou_final": 0.0, ...}, ...},
      "history": [{"date": "...", "commit": "...", "reason": "why the values changed"}]
    }

A metric passes when ``|now - golden| <= abs``; a count when ``|now - golden| <= counts_rel * golden``
(0: exact). A cell missing, failed or new is a regression too. Exactness only holds on the same
input: when the scans' ``data_sha256`` differs from the golden's (the simulator's ray casts land a
hair differently on another CPU), each bound widens to the ``other_data`` entry's where that is
larger, and the caller says why. Values only change with
``.ci/smoke.py --update --reason "..."``, which appends to ``history``.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from mos4d_bench.results import read_json
from mos4d_bench.suites.spec import frames_of

METRICS = ["iou_final", "iou_online", "precision", "recall"]
COUNTS = ["tp", "fp", "fn", "n_scans"]
DEFAULT_TOLERANCE = {"abs": 1e-6, "counts_rel": 0.0}


@dataclass
class Difference:
    """One compared value (or a whole cell that is missing, failed or new)."""

    cell: str
    key: str
    golden: Any
    now: Any
    tolerance: str
    ok: bool

    def row(self) -> list[str]:
        def text(v: Any) -> str:
            if isinstance(v, float):
                return f"{v:.8f}"
            return "-" if v is None else str(v)

        diff = "-"
        if isinstance(self.golden, (int, float)) and isinstance(self.now, (int, float)):
            diff = f"{self.now - self.golden:+.3g}"
        return [self.cell, self.key, text(self.golden), text(self.now), diff, self.tolerance,
                "ok" if self.ok else "REGRESSION"]


def tolerance_for(golden: dict[str, Any], cell: str, method: str | None, same_data: bool = True) -> dict[str, float]:
    table = golden.get("tolerance") or {}
    tol = {**DEFAULT_TOLERANCE, **table.get("default", {}), **table.get(method or "", {}), **table.get(cell, {})}
    if not same_data and "other_data" in table:
        wide = table["other_data"]
        tol = {**tol, **{k: max(tol[k], wide[k]) for k in ("abs", "counts_rel") if k in wide}}
    return tol


def _number(value: Any) -> float | None:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    return float(value)


def compare(golden: dict[str, Any], cells: dict[str, dict[str, Any]], same_data: bool = True) -> list[Difference]:
    """Every golden value against ``cells`` (cell id -> ``{"status", "method", metric: value, ...}``).

    ``same_data=False``: the scans differ from the golden's, so the ``other_data`` bounds apply.
    """
    metrics, counts = golden.get("metrics", METRICS), golden.get("counts", COUNTS)
    out: list[Difference] = []
    for cell, expected in golden["cells"].items():
        now = cells.get(cell)
        tol = tolerance_for(golden, cell, expected.get("method"), same_data)
        if now is None:
            out.append(Difference(cell, "(cell)", "ok", "missing", "-", False))
            continue
        if now.get("status", "ok") != "ok":
            out.append(Difference(cell, "(cell)", "ok", f"failed: {now.get('error')}", "-", False))
            continue
        for key in metrics:
            want, got = _number(expected.get(key)), _number(now.get(key))
            ok = ((want is None and got is None)
                  or (want is not None and got is not None and abs(got - want) <= tol["abs"]))
            out.append(Difference(cell, key, want, got, f"abs {tol['abs']:g}", ok))
        for key in counts:
            want, got = expected.get(key), now.get(key)
            limit = tol["counts_rel"] * abs(want) if want is not None else 0
            ok = want == got or (want is not None and got is not None and abs(got - want) <= limit)
            out.append(Difference(cell, key, want, got, "exact" if not limit else f"rel {tol['counts_rel']:g}", ok))
    for cell in sorted(set(cells) - set(golden["cells"])):
        out.append(Difference(cell, "(cell)", "absent", "new", "-", False))
    return out


def regressions(differences: list[Difference]) -> list[Difference]:
    return [d for d in differences if not d.ok]


def diff_table(differences: list[Difference]) -> str:
    """A plain-text table (CI logs) of the given differences."""
    header = ["cell", "value", "golden", "now", "diff", "tolerance", "status"]
    rows = [header] + [d.row() for d in differences]
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def cells_from_suite_dir(out: str | Path) -> dict[str, dict[str, Any]]:
    """Per-cell values from a suite's output folder (its ``leaderboard.csv`` and summaries)."""
    out = Path(out)
    board = pd.read_csv(out / "leaderboard.csv")
    cells: dict[str, dict[str, Any]] = {}
    for row in board.to_dict("records"):
        entry = {"status": row.get("status"), "method": row.get("method"), "error": row.get("error")}
        summary = out / row["cell"] / "summary.json"
        if row.get("status") == "ok" and summary.is_file():
            s = read_json(summary)
            entry.update({k: s.get(k) for k in METRICS + COUNTS})
        cells[row["cell"]] = entry
    return cells


def data_sha256(root: str | Path, sequences: list[str], frames: Any = None) -> str:
    """A fingerprint of the scans, labels and poses a suite reads (tells a changed world from a changed score)."""
    digest = hashlib.sha256()
    for seq in sequences:
        folder = Path(root) / "sequences" / seq
        span = frames_of(frames, seq)
        for sub in ("velodyne", "labels"):
            for path in sorted((folder / sub).glob("*")):
                if span is None or span[0] <= int(path.stem) < span[1]:
                    digest.update(path.name.encode())
                    digest.update(path.read_bytes())
        for name in ("poses.txt", "times.txt", "calib.txt"):
            if (folder / name).is_file():
                digest.update((folder / name).read_bytes())
    return digest.hexdigest()
