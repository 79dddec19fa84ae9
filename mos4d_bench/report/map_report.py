"""A map-scored suite's part of its report (``[maps]``): SA, DA, AA, HA with their intervals, the map points
of each kind, the bar chart of the scores and the bird's-eye picture of one cell's map (``[report] map_view``).

The picture is drawn from the pixels the chosen cell's run keeps (``CELL/seq_XX/map_views.npz``); a build
without that run folder (a cell taken back from the committed table) keeps the committed picture.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from mos4d_bench.maps.units import KINDS, UNITS, VIEWS
from mos4d_bench.suites.files import slug
from mos4d_bench.suites.maps import SCORES, SuiteMaps
from mos4d_bench.suites.spec import Suite
from mos4d_bench.viz.maps import birds_eye, map_score_chart

COUNT_COLUMNS = ("n_map_units", "n_gt_static", "n_gt_dynamic", "n_static_kept", "n_static_removed",
                 "n_dynamic_removed", "n_dynamic_kept")


def shown_maps(board: pd.DataFrame) -> pd.DataFrame:
    """The board as its table shows it: ``SA`` as ``99.73 [99.70, 99.76]`` (percent), counts as whole numbers."""
    shown = board.copy()
    for name in SCORES:
        if name not in shown:
            continue
        value = pd.to_numeric(shown[name], errors="coerce")
        lo = pd.to_numeric(shown.get(f"{name}_lo", value), errors="coerce")
        hi = pd.to_numeric(shown.get(f"{name}_hi", value), errors="coerce")
        shown[name] = ["" if pd.isna(v) else f"{v:.2f} [{a:.2f}, {b:.2f}]" if np.isfinite(a) and np.isfinite(b)
                       else f"{v:.2f}" for v, a, b in zip(value, lo, hi)]
    for name in COUNT_COLUMNS:
        if name in shown:
            shown[name] = ["" if pd.isna(v) else f"{int(v)}" for v in pd.to_numeric(shown[name], errors="coerce")]
    return shown


def map_lines(suite: Suite, maps: SuiteMaps | None) -> list[str]:
    """How the maps were made and scored, and how their intervals were."""
    spec = suite.maps
    lines = [f"- maps: each sequence's final labels accumulated into maps of {spec.block} consecutive scans (the "
             "last one shorter when the sequence does not divide), each the world-frame points within the "
             "evaluation range; a labelled ground-truth point counts as kept when a cleaned-map point lies within "
             f"{spec.match} m (KTH-RPL/DynamicMap_Benchmark's SA, DA, AA, HA, in percent)"]
    if maps is not None and maps.n_units:
        lines.append(f"- map intervals: {maps.describe()}")
    return lines


def _units_row(seq_dir: Path, unit: int) -> dict | None:
    path = seq_dir / UNITS
    if not path.is_file():
        return None
    rows = pd.read_csv(path)
    found = rows[rows["unit"] == unit]
    return found.iloc[0].to_dict() if len(found) else None


def map_view(suite: Suite, board: pd.DataFrame, out: Path, run_dir: Path) -> Path | None:
    """``NAME-map.png``: the chosen cell's map of one unit from above; the committed one when the run is not here."""
    view = suite.report.map_view
    if view is None:
        return None
    target = out / f"{suite.stem}-map.png"
    seq_dir = run_dir / slug(view.cell) / f"seq_{slug(view.sequence)}"
    status = dict(zip(board["cell"], board["status"])) if "status" in board else {}
    row = _units_row(seq_dir, view.unit)
    if status.get(view.cell) != "ok" or row is None or not (seq_dir / VIEWS).is_file():
        return target if target.is_file() else None
    data = np.load(seq_dir / VIEWS)
    at, on_path = data["unit"] == view.unit, data["path_unit"] == view.unit
    counts = {0: row["n_static_kept"], 1: row["n_gt_static"] - row["n_static_kept"], 2: row["n_dynamic_removed"],
              3: row["n_gt_dynamic"] - row["n_dynamic_removed"]}
    labels = {k: f"{KINDS[k]}: {int(counts[k]):,} points" for k in KINDS}
    sa = 100 * row["n_static_kept"] / row["n_gt_static"] if row["n_gt_static"] else float("nan")
    da = 100 * row["n_dynamic_removed"] / row["n_gt_dynamic"] if row["n_gt_dynamic"] else float("nan")
    title = (f"{view.cell}: the cleaned map of sequence {view.sequence}, scans {int(row['first_scan'])}-"
             f"{int(row['last_scan'])} (map {view.unit}), seen from above: SA {sa:.2f}, DA {da:.2f}\n"
             f"(each pixel {float(data['resolution']):g} m; dynamic and wrong points drawn a pixel wider)")
    return birds_eye(data["x"][at], data["y"][at], data["kind"][at], float(data["resolution"]),
                     data["path"][on_path], labels, target, title)


def map_figures(suite: Suite, board: pd.DataFrame, out: Path, run_dir: Path) -> list[Path]:
    """The scores' bar chart (``NAME.png``) and the bird's-eye picture (``NAME-map.png``)."""
    found = [map_score_chart(board, out / f"{suite.stem}.png", suite.report.title),
             map_view(suite, board, out, run_dir)]
    return [f for f in found if f is not None]
