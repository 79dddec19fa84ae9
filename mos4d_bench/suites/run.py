"""``run_suite``: every unfinished cell of a suite on a backend, then the suite's own table and plots."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pandas as pd

from mos4d_bench.provenance import provenance
from mos4d_bench.results import write_json
from mos4d_bench.suites import cells as cells_mod
from mos4d_bench.suites.backends import CellOps, make_backend
from mos4d_bench.suites.board import draw_sweep, leaderboard, write_leaderboard
from mos4d_bench.suites.by_range import range_table, write_range_table
from mos4d_bench.suites.census import suite_census
from mos4d_bench.suites.files import choose_cells, chosen_models, expand_cells, load_suite
from mos4d_bench.suites.intervals import add_intervals, suite_scans
from mos4d_bench.suites.maps import add_map_intervals, suite_maps
from mos4d_bench.suites.models import train_missing as train_models
from mos4d_bench.suites.spec import Cell, Suite
from mos4d_bench.viz.plots import grid_bar_chart


def cell_ops() -> CellOps:
    """The cell functions a backend runs, looked up now (so a caller may wrap one, e.g. to count calls)."""
    c = cells_mod
    return CellOps(run_cell=c.run_cell, run_sequence=c.run_sequence, finish_cell=c.finish_cell,
                   record_failure=c.record_failure, missing_models=c.missing_models,
                   sequence_finished=c.sequence_finished, sequence_dir=c.sequence_dir)


def run_suite(suite: str | Path | Suite, out: str | Path, data: str | Path | None = None, jobs: int = 1,
              on_cell: Callable[[Cell, Path, int, int], None] | None = None, logger: Any = None,
              log_runs: bool = False, force: bool = False, backend: Any = "local", address: str | None = None,
              train_missing: bool = False, only: list[str] | None = None,
              sequences: list[str] | None = None, census: str | Path | None = None,
              on_note: Callable[[str], None] | None = None) -> pd.DataFrame:
    """Run every unfinished cell of a suite and write ``leaderboard.csv`` / ``.md`` / ``.png`` in ``out``.

    Args:
        suite: a suite file, or a suite loaded (:func:`~mos4d_bench.suites.files.load_suite`) or made from a
            table (:func:`~mos4d_bench.suites.schema.parse_suite`).
        out: the suite's output folder (one sub-folder per cell).
        data: overrides the suite's dataset root.
        jobs: cells run in a pool of this many processes (1: in this process).
        on_cell: called as ``on_cell(cell, written_path, done, total)`` after each cell.
        logger: a rerun logger; receives a bar chart of the cells' final IoU.
        log_runs: also record every scan of every cell to ``logger`` (in-process runs only).
        force: run every cell again, finished or not.
        backend: ``"local"`` (``jobs`` processes), ``"ray"`` (tasks on ``address``, or a local Ray
            instance), or a backend object (:mod:`mos4d_bench.suites.backends`).
        address: the Ray cluster for ``backend="ray"``.
        train_missing: first run the suite's ``[train]`` commands of models without weights.
        only: run just the cells whose id matches one of these shell-style patterns (the others
            are left as they are: finished, or shown as not run). Processes or machines sharing
            the output folder can each take a part of a suite this way.
        sequences: run just these of each cell's sequences; a cell missing others stays ``partial k/n
            sequences`` (no figures) until a later run, anywhere, finishes it.
        census: the suite's label census file (default ``OUT/census.csv.gz``): reused while current, else
            counted from the data and written there (:mod:`mos4d_bench.suites.census`); it gives the
            table its ``fp_static_share`` columns.
        on_note: receives one line about the census (counted, or why there is none).

    Returns:
        The leaderboard (also written), one row per cell, sorted by final IoU.
    """
    suite = suite if isinstance(suite, Suite) else load_suite(suite)
    out = Path(out)
    if train_missing:
        train_models(suite, names=chosen_models(suite, out, data, only))
    cells = expand_cells(suite, out, data)
    chosen_ids = {c.id for c in choose_cells(cells, only)}
    write_json(out / "suite.json", {"suite": suite.to_dict(), "cells": [c.id for c in cells],
                                    "provenance": provenance(suite.run.seed)})
    done = [] if force else [c for c in cells if cells_mod.cell_finished(c)]
    todo = [c for c in cells if c not in done and c.id in chosen_ids]
    count = len(done)
    for cell in done:
        if on_cell:
            on_cell(cell, cell.folder / "summary.json", count, len(cells))

    def done_one(cell: Cell, path: Path) -> None:
        nonlocal count
        count += 1
        if on_cell:
            on_cell(cell, path, count, len(cells))

    if isinstance(backend, str):
        backend = make_backend(backend, jobs=jobs, address=address, logger=logger if log_runs else None)
    if sequences is not None:
        unknown = sorted(set(sequences) - set(suite.dataset.sequences))
        if unknown:
            raise ValueError(f"--sequences {', '.join(unknown)}: not sequences of suite {suite.name} "
                             f"({', '.join(suite.dataset.sequences)})")
    backend.run(todo, force, done_one, cell_ops(), sequences=sequences)
    labels = suite_census(suite, census or out / "census.csv.gz", data, on_note=on_note)
    board = suite_board(suite, cells, labels)
    write_leaderboard(board, out, title=suite.title)
    if suite.report.by_range:
        ok = set(board.loc[board["status"] == "ok", "cell"])
        write_range_table(range_table(cells, ok, labels), out / "by_range.csv", out / "by_range.md", suite.title)
    grid_bar_chart(board, out / "leaderboard.png", title=f"{suite.title}: final IoU_MOS")
    if suite.report.sweep:  # e.g. the prior sweep's figure: one line per window variant
        draw_sweep(board, suite.report.sweep, out / "sweep.png", suite.title)
    if logger is not None:
        ok = board[board["status"] == "ok"]
        logger.log_grid(list(ok["cell"]), [float(v) for v in ok["iou_final"]])
    return board


def suite_board(suite: Suite, cells: list[Cell], census: pd.DataFrame | None = None) -> pd.DataFrame:
    """The suite's table as its cell folders hold it now: ok, stale, failed or not run; intervals on the ok
    ones, and their ``fp_static_share`` when the suite's label census covers their scans (and a map-scored
    suite's SA, DA, AA, HA)."""
    board = leaderboard([cells_mod.cell_row(c) for c in cells], by=suite.report.rank_by)
    ok = set(board.loc[board["status"] == "ok", "cell"]) if "status" in board else set()
    scans = suite_scans(suite, cells, ok)
    scans.set_census(census)
    board = add_intervals(board, scans)
    return add_map_intervals(board, suite_maps(suite, cells, ok)) if suite.maps else board


def gather_suite(suite: Suite, out: str | Path, data: str | Path | None = None,
                 census: str | Path | None = None) -> pd.DataFrame | None:
    """The table of a suite run earlier into ``out``, without running anything (None when nothing ran there);
    ``census`` as :func:`run_suite` takes it, but only reused, never counted."""
    cells = expand_cells(suite, out, data, resolve=False)
    if not any(c.folder.is_dir() for c in cells):
        return None
    labels = suite_census(suite, census or Path(out) / "census.csv.gz", data, count=False,
                          also=Path(out) / "census.csv.gz")
    return suite_board(suite, cells, labels)
