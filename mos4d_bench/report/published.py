"""Published reference rows: the paper's numbers beside what this harness ran, never ranked among them.

The numbers live in a versioned data file, ``mos4d_bench/data/published_v1.toml``, each table with
its citation (the 4DMOS paper's Tables I and II). A suite shows one with ``[report] published =
"semantickitti-table1"`` (``false`` shows none): its table gets the published rows after the
ranked ones, without a rank and marked "published, not run here", and a section lists each
published number with the cells that ran the same system here (matched by method name: a row's
``method``) and the difference, run here minus published.

Example:
    >>> rows = published_rows("semantickitti-table1")
    >>> [(r["system"], r["iou"]) for r in rows if r["method"] == "mos4d"]
    [('4DMOS', 0.652)]
"""

from __future__ import annotations

from functools import cache
from importlib import resources
from typing import Any

import pandas as pd

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

PUBLISHED_FILE = "published_v1.toml"
MARK = "published, not run here"


@cache
def load_published() -> dict[str, Any]:
    """The data file as a dict (``sources``, ``tables``)."""
    return tomllib.loads(resources.files("mos4d_bench").joinpath("data", PUBLISHED_FILE).read_text())


def published_tables() -> list[str]:
    return sorted(load_published()["tables"])


def published_rows(table: str) -> list[dict[str, Any]]:
    """One table's rows: ``system``, ``iou`` (a fraction, like every row of the harness), ``iou_percent``
    (the paper's figure), ``method`` (the harness method of the same system, or None) and ``citation``."""
    data = load_published()
    if table not in data["tables"]:
        raise ValueError(f"unknown published table {table!r} (in {PUBLISHED_FILE}: {', '.join(published_tables())})")
    spec = data["tables"][table]
    citation = f"{data['sources'][spec['source']]['citation']}, {spec['where']}"
    return [{"system": row["system"], "iou": round(float(row["iou_percent"]) / 100, 6),
             "iou_percent": float(row["iou_percent"]), "method": row.get("method"), "citation": citation}
            for row in spec["rows"]]


def with_published_rows(shown: pd.DataFrame, table: str) -> pd.DataFrame:
    """The shown table with the published rows appended: no rank, marked :data:`MARK`, only ``iou_final`` filled."""
    rows = [{"rank": "", "cell": f"{r['system']} ({MARK})", "iou_final": f"{r['iou']:.4f}", "status": MARK}
            for r in published_rows(table)]
    kept = [c for c in shown.columns if c in ("rank", "cell", "iou_final", "status")]
    extra = pd.DataFrame(rows).reindex(columns=kept)
    return pd.concat([shown.astype(object), extra.astype(object)], ignore_index=True)


def comparison(board: pd.DataFrame, table: str) -> pd.DataFrame:
    """Each published row with every finished cell of the same method run here and the difference (here - published)."""
    out = []
    ok = board[board["status"] == "ok"] if "status" in board else board
    for r in published_rows(table):
        base = {"system": r["system"], "published_iou_final": r["iou"], "published_percent": r["iou_percent"],
                "citation": r["citation"]}
        cells = ok[ok["method"] == r["method"]] if r["method"] and "method" in ok else ok.iloc[0:0]
        if cells.empty:
            out.append({**base, "cell": None, "iou_final_here": None, "difference": None})
        for _, cell in cells.iterrows():
            here = pd.to_numeric(pd.Series([cell.get("iou_final")]), errors="coerce").iloc[0]
            out.append({**base, "cell": cell["cell"], "iou_final_here": None if pd.isna(here) else float(here),
                        "difference": None if pd.isna(here) else float(here) - r["iou"]})
    return pd.DataFrame(out)


def published_lines(board: pd.DataFrame, table: str) -> list[str]:
    """The Markdown section: where the numbers come from, and each one beside the same system run here."""
    compared = comparison(board, table)
    spec = load_published()["tables"][table]
    lines = ["", f"## Published reference rows ({MARK})", "",
             f"{spec['title']}, from {compared['citation'].iloc[0]} ({spec['split']}). These numbers were not run by "
             "this harness and are never ranked among its rows; where the same system ran here (same method), its cell "
             "and the difference (run here - published) follow. The paper's data, implementations and training differ "
             "from this suite's.", "",
             "| system | published iou_final | cell run here | iou_final run here | difference |",
             "|---|---|---|---|---|"]
    for _, row in compared.iterrows():
        here = "" if pd.isna(row["iou_final_here"]) else f"{row['iou_final_here']:.4f}"
        diff = "" if pd.isna(row["difference"]) else f"{row['difference']:+.4f}"
        cell = row["cell"] if isinstance(row["cell"], str) else "not run here"
        published = f"{row['published_iou_final']:.4f} ({row['published_percent']:g} %)"
        lines.append(f"| {row['system']} | {published} | {cell} | {here} | {diff} |")
    return lines
