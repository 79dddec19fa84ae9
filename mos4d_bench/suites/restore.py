"""Cells taken back from a committed table instead of run again, so a clone (or a machine whose run
folders are gone) re-runs only the cells whose code, weights or settings changed.

A committed row is taken back when it finished (``ok``), ran with the fingerprint the current code
and weights give its cell, has the cell's parameters (paths compared by file name: what a weights
file holds is in the fingerprint, a memo folder is not an input), and the committed per-scan counts
(``NAME.scans.csv.gz``) cover the suite's scans. Its folder then holds ``summary.json`` marked
``restored`` (the committed figures, the commit they ran at, and the current cell config) and
``counts.csv.gz`` (its per-scan counts), which :func:`~mos4d_bench.suites.cells.cell_row` and
:func:`~mos4d_bench.suites.intervals.scan_counts` read as they read a run. A folder that exists is
not replaced, except where it is stale and the committed row is current (a revalidation since vouches
for the current code): a restored copy is then written again, and a run folder of older code is moved to
``RUNS/NAME/superseded/CELL`` first, so nothing computed is lost. A restored cell whose code changes
later and that the committed table does not vouch for is stale and runs again like any other.
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from mos4d_bench.results import write_json
from mos4d_bench.suites.files import expand_cells
from mos4d_bench.suites.identity import cell_state
from mos4d_bench.suites.maps import RESTORED_UNITS, SCORES, UNITS_SUFFIX, read_units, same_units
from mos4d_bench.suites.spec import Cell, Suite

RESTORED_COUNTS = "counts.csv.gz"  # a restored cell's per-scan counts (intervals.COUNT_COLUMNS)
# Columns of a table that are not a cell's own figures: its identity, or derived when the table is written.
DERIVED = ("rank", "cell", "method", "params", "role", "fingerprint", "status", "error", "ran_fingerprint",
           "ran_code", "ran_inputs",
           "iou_final_lo", "iou_final_hi", "iou_online_lo", "iou_online_hi",
           *(f"{score}_{end}" for score in SCORES for end in ("lo", "hi")))


# Columns read as text whatever they hold (a commit or fingerprint of digits only is not a number).
TEXT = ("cell", "method", "params", "role", "fingerprint", "ran_fingerprint", "ran_code", "ran_inputs", "commit",
        "settings", "pose_source", "status", "error", "revalidation")


def comparable(value: Any) -> Any:
    """Parameters as compared across machines: a path by its file name, the rest as it is."""
    if isinstance(value, dict):
        return {k: comparable(v) for k, v in value.items()}
    if isinstance(value, list):
        return [comparable(v) for v in value]
    if isinstance(value, str) and "/" in value:
        return Path(value).name
    return value


def _plain(value: Any) -> Any:
    if isinstance(value, float) and math.isnan(value):
        return None
    return value.item() if hasattr(value, "item") else value


def restorable(cell: Cell, row: dict[str, Any] | None, counts: pd.DataFrame | None,
               sequences: list[str], units: pd.DataFrame | None = None) -> bool:
    """True when the committed ``row`` and ``counts`` (and a map-scored cell's ``units``) are what running
    ``cell`` now would give."""
    if row is None or counts is None or row.get("status") != "ok":
        return False
    if cell.maps is not None and not same_units(cell, units):
        return False
    if str(row.get("ran_fingerprint")) != cell.fingerprint["sha256"]:
        return False
    try:
        theirs = json.loads(row["params"]) if isinstance(row.get("params"), str) else {}
    except ValueError:
        return False
    if comparable(theirs) != comparable(cell.params):
        return False
    return list(dict.fromkeys(counts["sequence"])) == list(sequences) and len(counts) == int(row.get("n_scans") or -1)


@dataclass
class Committed:
    """A suite's committed table (one row per cell, read as text where it must be), per-scan counts, and the
    per-unit map counts of a map-scored suite (``NAME.maps.csv.gz``, beside the table)."""

    rows: dict[str, dict[str, Any]]
    counts: dict[str, pd.DataFrame]
    table: Path
    units: dict[str, pd.DataFrame] = field(default_factory=dict)

    @classmethod
    def read(cls, table: str | Path, scans: str | Path) -> Committed:
        """``NAME.csv`` and ``NAME.scans.csv.gz``; either may be missing (no rows, no counts)."""
        table, scans = Path(table), Path(scans)
        rows = ({r["cell"]: r for r in pd.read_csv(table, dtype=dict.fromkeys(TEXT, str)).to_dict("records")}
                if table.is_file() else {})
        counts = {}
        if scans.is_file():
            frame = pd.read_csv(scans, dtype={"sequence": str, "cell": str})
            counts = {str(c): f.drop(columns="cell").reset_index(drop=True)
                      for c, f in frame.groupby("cell", sort=False)}
        return cls(rows, counts, table, read_units(table.with_name(table.stem + UNITS_SUFFIX)))

    def figures(self, cell_id: str) -> dict[str, Any]:
        """A row's own figures (what a restored cell shows), without its identity and derived columns."""
        row = self.rows[cell_id]
        return {k: _plain(v) for k, v in row.items() if k not in DERIVED and not k.startswith("param.")}


def write_restored(cell: Cell, committed: Committed, figures: dict[str, Any] | None = None) -> Path:
    """A folder for ``cell`` holding its committed row and counts as a run would (``summary.json`` marked
    ``restored``, ``counts.csv.gz``). ``cell`` is the config recorded there: with the fingerprint the row
    ran under when the current code is not known to reproduce it (the row then shows as stale)."""
    folder = cell.folder
    folder.mkdir(parents=True, exist_ok=True)
    committed.counts[cell.id].to_csv(folder / RESTORED_COUNTS, index=False, compression={"method": "gzip", "mtime": 0})
    if cell.maps is not None and cell.id in committed.units:
        committed.units[cell.id].to_csv(folder / RESTORED_UNITS, index=False,
                                        compression={"method": "gzip", "mtime": 0})
    figures = committed.figures(cell.id) if figures is None else figures
    write_json(folder / "summary.json", {
        "level": "cell", "status": "ok", "cell": cell.to_dict(), "suite": cell.suite, "seed": cell.seed,
        "restored": {"table": str(committed.table), "commit": figures.get("commit"), "figures": figures},
        "provenance": {"git_commit": figures.get("commit") or "unknown"}})
    return folder


def _supersede(folder: Path) -> None:
    """Make room for a restored copy: an old run is kept under ``superseded/``, an old copy is dropped."""
    if any(folder.glob("seq_*")):
        target = folder.parent / "superseded" / folder.name
        shutil.rmtree(target, ignore_errors=True)
        target.parent.mkdir(parents=True, exist_ok=True)
        folder.rename(target)


def restore_cells(suite: Suite, runs: str | Path, table: str | Path, scans: str | Path,
                  data: str | Path | None = None) -> list[str]:
    """Write a restored folder in ``runs`` for every cell of ``suite`` whose committed row in ``table`` (with
    its counts in ``scans``) is current and whose folder there is missing or stale (a result, run or
    restored, of the code before a revalidation made the row current again); returns their ids."""
    if not Path(table).is_file() or not Path(scans).is_file():
        return []
    committed = Committed.read(table, scans)
    sequences = list(suite.dataset.sequences)
    restored = []
    for cell in expand_cells(suite, runs, data, resolve=False):
        if cell.folder.exists() and cell_state(cell)[0] != "stale":
            continue
        if not restorable(cell, committed.rows.get(cell.id), committed.counts.get(cell.id), sequences,
                          committed.units.get(cell.id)):
            continue
        if cell.folder.exists():
            _supersede(cell.folder)
        write_restored(cell, committed)
        restored.append(cell.id)
    return restored
