"""A run folder's label census: ``census.csv`` beside ``per_scan.csv``, and ``fp_static_share`` in its summary.

The runner scores TP/FP/FN; the static points a method could have marked moving are counted in the
same pass by a :class:`~mos4d_bench.scoring.census.CensusCapture` (``run`` and every suite cell's
sequences use one), so a run says what share of static structure it invented motion on, with the
same circular block bootstrap interval as its IoU_MOS. ``compare`` pairs two runs' shares from
these files.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from mos4d_bench.results import per_scan, sequence_lengths, write_json
from mos4d_bench.scoring.bootstrap import Bootstrap
from mos4d_bench.scoring.census import fp_share_figures

CENSUS_FILE = "census.csv"


def add_fp_shares(out: str | Path, summary: dict[str, Any], rows: list[dict[str, int]]) -> dict[str, Any]:
    """Write ``OUT/census.csv`` and add ``fp_static_share`` / ``fp_static_share_online`` (with ``_ci``) to
    ``OUT/summary.json``; returns the summary (unchanged when no scan was labelled)."""
    out = Path(out)
    if not summary.get("n_labeled_scans") or not rows:
        return summary
    census = pd.DataFrame(rows).drop_duplicates("scan_index", keep="last")
    census.to_csv(out / CENSUS_FILE, index=False)
    scans = per_scan(out).merge(census, on="scan_index", how="left", validate="one_to_one")
    boot = Bootstrap()
    figures = fp_share_figures({m: scans[f"fp_{m}"].to_numpy() for m in ("final", "online")},
                               scans["n_static"].fillna(0).to_numpy(), sequence_lengths(scans), boot.block,
                               boot.resamples, boot.level, boot.seed)
    summary = {**summary, **figures, "fp_static_share_bootstrap": boot.describe()}
    write_json(out / "summary.json", summary)
    return summary


def run_census(run_dir: str | Path) -> pd.DataFrame | None:
    """The census of a run folder or a suite cell (``seq_*/census.csv``), with a ``sequence`` column; None
    when any of its sequences has none (a run made before runs counted their labels)."""
    root = Path(run_dir)
    if (root / "per_scan.csv").is_file():
        folders = [root]
    else:
        folders = sorted(p.parent for p in root.glob("seq_*/per_scan.csv"))
    tables = []
    for folder in folders:
        if not (folder / CENSUS_FILE).is_file():
            return None
        table = pd.read_csv(folder / CENSUS_FILE)
        sequence = per_scan(folder)["sequence"].iloc[0] if len(table) else ""
        tables.append(table.assign(sequence=str(sequence)))
    return pd.concat(tables, ignore_index=True) if tables else None
