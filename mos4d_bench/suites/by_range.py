"""A suite's table by range bin: each cell's final IoU_MOS, precision, recall and fp_static_share per bin.

``[report] by_range = true`` asks for it (the real-sample suite does: on real scans false alarms
and misses are not spread evenly over range). The TP/FP/FN per bin are the cells' own final
breakdowns (``summary.json``, the scorer's bins); the static points per bin come from the suite's
label census (:mod:`mos4d_bench.suites.census`). Point figures only: per-scan counts by bin are
not kept, so the bins carry no interval (the overall row of the main table does).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from mos4d_bench.results import read_json
from mos4d_bench.scoring.census import RANGE_NAMES
from mos4d_bench.suites.spec import Cell

COLUMNS = ["cell", "range_m", "iou_final", "precision", "recall", "fp_static_share", "n_moving", "n_static"]


def _ratio(num: float, den: float) -> float:
    return num / den if den else np.nan


def range_table(cells: list[Cell], ok: set[str], census: pd.DataFrame | None) -> pd.DataFrame:
    """One row per finished cell and range bin (cells in the given order); empty when none has a breakdown."""
    static = ({name: int(census[f"n_static_{name}"].sum()) for name in RANGE_NAMES}
              if census is not None and all(f"n_static_{n}" in census for n in RANGE_NAMES) else {})
    rows = []
    for cell in cells:
        path = cell.folder / "summary.json"
        if cell.id not in ok or not path.is_file():
            continue
        bins = ((read_json(path).get("final") or {}).get("breakdown") or {}).get("range_m") or []
        for b in bins:
            tp, fp, fn = b["tp"], b["fp"], b["fn"]
            n_static = static.get(b["bin"])
            rows.append({"cell": cell.id, "range_m": b["bin"], "iou_final": _ratio(tp, tp + fp + fn),
                         "precision": _ratio(tp, tp + fp), "recall": _ratio(tp, tp + fn),
                         "fp_static_share": _ratio(fp, n_static) if n_static is not None else np.nan,
                         "n_moving": tp + fn, "n_static": n_static})
    return pd.DataFrame(rows, columns=COLUMNS)


def range_markdown(table: pd.DataFrame) -> str:
    """The table wide: one row per cell, one column group per bin (``IoU / P / R / fp``)."""
    if table.empty:
        return "No cell has a range breakdown yet.\n"
    bins = list(dict.fromkeys(table["range_m"]))
    head = "| cell | " + " | ".join(f"{b}: IoU / P / R / fp_static_share" for b in bins) + " |"
    lines = [head, "|" + "---|" * (len(bins) + 1)]

    def text(v: float) -> str:
        return "-" if pd.isna(v) else f"{v:.4f}"

    for cell, rows in table.groupby("cell", sort=False):
        by_bin = rows.set_index("range_m")
        cells = [" / ".join(text(by_bin.loc[b, c]) for c in ("iou_final", "precision", "recall", "fp_static_share"))
                 if b in by_bin.index else "" for b in bins]
        lines.append(f"| {cell} | " + " | ".join(cells) + " |")
    moving = table.groupby("range_m", sort=False)["n_moving"].first()
    static = table.groupby("range_m", sort=False)["n_static"].first()
    lines += ["", "Points per bin (labelled, inside the evaluation range): " +
              "; ".join(f"{b}: {int(moving[b])} moving, {'?' if pd.isna(static[b]) else int(static[b])} static"
                        for b in bins)]
    return "\n".join(lines) + "\n"


def write_range_table(table: pd.DataFrame, csv_path: Path, md_path: Path, title: str) -> list[Path]:
    """``csv_path`` (long: one row per cell and bin) and ``md_path`` (wide)."""
    table.to_csv(csv_path, index=False)
    md_path.write_text(f"# {title}: by range\n\nFinal labels; per bin: IoU_MOS / precision / recall / "
                       "fp_static_share (static points of the bin marked moving).\n\n" + range_markdown(table))
    return [csv_path, md_path]
