"""A suite's label census: moving and static points per scan, counted once from its data for every cell.

The share of static points a method marks moving (``fp_static_share``) needs, per scan, the static
points the evaluation counts; they depend on the labels and the range only, so one census serves
every cell of a suite, the committed ones included: ``FP = union - n_moving`` per scan, from the
counts a table already holds (:mod:`mos4d_bench.suites.intervals`). The census is committed beside
the table (``NAME.census.csv.gz``) with the fingerprint of what it was counted with (the census
code, the reader, the dataset and the evaluation range), so a clone shows the column without the
data, and ``leaderboard --check`` names a census the current code would count differently.
"""

from __future__ import annotations

import gzip
import hashlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd

from mos4d_bench.datasets import available_datasets, open_sequence
from mos4d_bench.fingerprint import code_fingerprint
from mos4d_bench.scoring.census import census_row, count_labels
from mos4d_bench.suites.files import resolve_root
from mos4d_bench.suites.spec import Suite

CENSUS_SUFFIX = ".census.csv.gz"
CENSUS_CODE = "mos4d_bench.scoring.census"
_HEADER = "# census "


class CensusError(ValueError):
    """A census that does not fit the counts it is meant to go with."""


def census_identity(suite: Suite) -> dict[str, Any]:
    """What a suite's census depends on: the code that counts and reads, the dataset and the range.

    Not the data root's path (a user's copy lives anywhere) nor the pose source (labels do not move).
    """
    ds, ev = suite.dataset, suite.evaluation
    reader = available_datasets().get(ds.format)
    roots = [CENSUS_CODE] + ([reader.partition(":")[0]] if reader else [])
    config = {"format": ds.format, "sequences": list(ds.sequences), "frames": ds.frames, "options": ds.options,
              "synthetic": ds.synthetic, "evaluation": ev.to_dict()}
    code = code_fingerprint(roots)["sha256"][:16]
    text = json.dumps({"code": code, "config": config}, sort_keys=True, default=str)
    return {"sha256": hashlib.sha256(text.encode()).hexdigest()[:16], "code": code}


def count_suite(suite: Suite, data: str | Path | None = None,
                on_sequence: Callable[[str], None] | None = None) -> pd.DataFrame:
    """Count the suite's scans from its data (``--data``, its root, or its synthetic world, built if need be)."""
    ds, ev = suite.dataset, suite.evaluation
    root = resolve_root(ds, data)
    max_range = float("inf") if ev.max_range is None else float(ev.max_range)
    frames = []
    for name in ds.sequences:
        if on_sequence:
            on_sequence(name)
        # The pose source is irrelevant to labels; identity spares a kiss-icp suite its odometry.
        seq = open_sequence(root, name, format=ds.format, frames=ds.frames_of(name), poses="identity", **ds.options)
        rows = [census_row(scan.index, count_labels(scan.points, scan.labels, ev.min_range, max_range))
                for scan in seq]
        frames.append(pd.DataFrame(rows).assign(sequence=str(name)))
    table = pd.concat(frames, ignore_index=True)
    return table[["sequence", *[c for c in table if c != "sequence"]]]


def write_census(table: pd.DataFrame, identity: dict[str, Any], path: str | Path) -> Path:
    """The census as gzipped CSV under a header line holding its identity (byte-stable: no gzip time stamp)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    body = table.to_csv(index=False)
    with open(path, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as f:
        f.write((_HEADER + json.dumps(identity, sort_keys=True) + "\n" + body).encode())
    return path


def read_census(path: str | Path) -> tuple[pd.DataFrame, dict[str, Any]] | None:
    """(table, identity) of a census file, or None when there is none or it cannot be read."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        with gzip.open(path, "rt") as f:
            header = f.readline()
            if not header.startswith(_HEADER):
                return None
            identity = json.loads(header[len(_HEADER):])
            table = pd.read_csv(f, dtype={"sequence": str})
    except (OSError, ValueError, EOFError):
        return None
    return table, identity


def suite_census(suite: Suite, committed: str | Path | None, data: str | Path | None = None,
                 count: bool = True, on_note: Callable[[str], None] | None = None,
                 also: str | Path | None = None) -> pd.DataFrame | None:
    """The suite's census: the committed one while its identity is current, else counted from the data.

    ``also``: another census to take when current (a suite run's own ``census.csv.gz``), copied to
    ``committed``. ``count=False`` (a gather without running) counts nothing. A census that cannot
    be counted (the data is not there) is None: the tables then show no ``fp_static_share``.
    """
    identity = census_identity(suite)
    for path in (committed, also):
        found = read_census(path) if path else None
        if found is not None and found[1].get("sha256") == identity["sha256"]:
            if committed and path != committed:
                write_census(found[0], identity, committed)
            return found[0]
    if not count:
        return None
    try:
        table = count_suite(suite, data)
    except (OSError, ValueError) as exc:  # DatasetError is a ValueError: no data here
        if on_note:
            on_note(f"{suite.stem}: no label census ({exc}); fp_static_share left out")
        return None
    if committed:
        write_census(table, identity, committed)
        if on_note:
            on_note(f"{committed}: label census of {len(table)} scans counted from the data")
    return table


def census_current(suite: Suite, path: str | Path) -> str | None:
    """Why a committed census is not current (None when it is)."""
    found = read_census(path)
    if found is None:
        return f"no label census {Path(path).name}"
    if found[1].get("sha256") != census_identity(suite)["sha256"]:
        return f"{Path(path).name} was counted with other code, data or range"
    return None
