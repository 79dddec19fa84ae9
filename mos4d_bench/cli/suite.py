"""``suite``: every cell of a suite file, with a progress bar, resumable, then the leaderboard."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd
import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from mos4d_bench.cli.app import app
from mos4d_bench.cli.common import sequence_ids, table_console, user_errors
from mos4d_bench.progress import Progress

if TYPE_CHECKING:
    from mos4d_bench.suites.spec import Suite

SHOWN = ("rank", "cell", "iou_final", "iou_online", "precision", "recall", "latency_ms_p50", "hz", "status")


def leaderboard_table(board: pd.DataFrame, title: str) -> Table:
    table = Table(title=title, title_justify="left")
    cols = [c for c in SHOWN if c in board]
    for col in cols:
        table.add_column(col, justify="left" if col in ("cell", "status") else "right")
    for _, row in board.iterrows():
        cells = []
        for col in cols:
            value = row[col]
            if col == "cell" and row.get("oracle", False):
                value = f"{value} (oracle)"
            if value is None or (isinstance(value, float) and pd.isna(value)):
                cells.append("")
            elif isinstance(value, float):
                cells.append(f"{value:.4f}" if abs(value) < 10 else f"{value:.0f}")
            else:
                cells.append(str(value))
        table.add_row(*cells, style="red" if row.get("status") == "failed" else None)
    if "oracle" in board and board["oracle"].any():
        table.caption = "(oracle): reads the ground truth; an upper bound"
    return table


def run_with_progress(suite: Suite, out: Path, data: Path | None, jobs: int, logger, log_runs: bool = False,
                      force: bool = False, backend="local", address: str | None = None,
                      only: list[str] | None = None, sequences: list[str] | None = None) -> pd.DataFrame:
    from mos4d_bench.suites import run_suite

    with Progress(None, "cells") as progress:

        def on_cell(cell, path, done, total):
            progress.total = total
            state = "failed" if path.name == "error.json" else "partial" if path.is_dir() else "ok"
            progress.describe(f"cells ({cell.id}: {state})")
            progress.update(done)

        return run_suite(suite, out, data=data, jobs=jobs, on_cell=on_cell, logger=logger, log_runs=log_runs,
                         force=force, backend=backend, address=address, only=only, sequences=sequences)


def prepare_models(suite: Suite, train_missing: bool, console: Console, names: list[str] | None = None) -> None:
    """Train the missing models (``--train-missing``) of the suite, or of ``names``, or say which commands make them."""
    from mos4d_bench.suites.models import model_of, model_status
    from mos4d_bench.suites.models import train_missing as train_models
    from mos4d_bench.suites.spec import referenced

    if train_missing:
        train_models(suite, names=names, echo=lambda text: console.print(f"[cyan]{escape(text)}[/cyan]"))
        return
    for name in referenced(suite.methods) if names is None else names:
        status = model_status(model_of(suite, name))
        if status.source == "missing":
            console.print(f"[yellow]model {name}: no weights at {escape(str(status.weights))}; its cells will fail. "
                          f"Train it with\n  {escape(status.command)}\nor add --train-missing[/yellow]")
        elif status.source == "partial":
            console.print(f"[yellow]model {name}: {escape(str(status.weights))} "
                          "is from an unfinished training run[/yellow]")


@app.command("suite")
@user_errors
def suite_command(
    suite: str = typer.Argument(..., help="A suite file (suites/NAME.toml) or its name."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder: one folder per cell, leaderboard.csv/.md/.png."),
    data: Path | None = typer.Option(None, "--data", "-d", help="Override the suite's dataset root."),
    jobs: int = typer.Option(1, "--jobs", "-j", help="Parallel processes: every sequence of every cell is one task."),
    rerun: Path | None = typer.Option(None, "--rerun", help="Write a bar chart of the grid to this .rrd file."),
    rerun_spawn: bool = typer.Option(False, "--rerun-spawn", help="Show it in a live rerun viewer."),
    backend: str = typer.Option("local", "--backend",
                                help="local (a process pool of --jobs) or ray (pip install mos4d-bench[ray])."),
    address: str | None = typer.Option(None, "--address",
                                       help="Ray cluster address (HOST:PORT or auto); default: a local Ray instance."),
    shared_fs: bool = typer.Option(False, "--shared-fs",
                                   help="Ray: the output folder is on a filesystem every node shares."),
    train_missing: bool = typer.Option(False, "--train-missing",
                                       help="First run the suite's [train] commands of models without weights."),
    cells: str | None = typer.Option(None, "--cells",
                                     help="Run only these cells: comma-separated ids or shell patterns (mos4d*); "
                                          "several processes or machines sharing --out can each take a part."),
    sequences: str | None = typer.Option(None, "--sequences",
                                         help="Run only these sequences of each cell (11,12 or a range 11-30); a "
                                              "cell missing others stays partial until a later run finishes it."),
) -> None:
    """Run every cell of a suite (finished cells are skipped) and print the leaderboard."""
    from mos4d_bench.suites import find_suite, load_suite
    from mos4d_bench.suites.backends import BackendError, make_backend
    from mos4d_bench.suites.files import chosen_models
    from mos4d_bench.viz import make_logger

    err = Console(stderr=True, soft_wrap=True)
    loaded = load_suite(find_suite(suite))
    given = data if data is not None else loaded.dataset.root
    if given is not None and not Path(given).expanduser().exists():
        # Every cell would fail on it: one line instead (a suite's comment says how to get its data).
        raise FileNotFoundError(f"{given}: no such dataset folder (suite {loaded.title}'s "
                                f"{'--data' if data is not None else '[dataset] root'}; give --data ROOT)")
    if backend == "local" and (address or shared_fs):
        raise BackendError("--address and --shared-fs are for --backend ray")
    # The local backend is built by run_suite (it records runs to --rerun); others are checked here.
    chosen = backend if backend == "local" else make_backend(backend, address=address, shared_fs=shared_fs)
    only = [c.strip() for c in cells.split(",") if c.strip()] if cells else None
    prepare_models(loaded, train_missing, err, chosen_models(loaded, out, data, only))  # checks --cells first
    logger = make_logger(rerun, spawn=rerun_spawn)
    try:
        board = run_with_progress(loaded, out, data, jobs, logger if logger.enabled else None, backend=chosen,
                                  only=only, sequences=sequence_ids(sequences) if sequences else None)
    finally:
        logger.close()
    title = f"{loaded.title} -> {out / 'leaderboard.md'}"
    table_console().print(leaderboard_table(board, title))
    failed = int((board["status"] == "failed").sum())
    waiting = int(board["status"].astype(str).str.startswith(("not run", "partial")).sum())
    if failed:
        Console(stderr=True).print(f"[red]{failed} cell(s) failed; tracebacks in their error.json[/red]")
    if waiting:  # outside --cells (another process's part), or interrupted: a later run resumes them
        Console(stderr=True).print(f"{waiting} cell(s) not run yet")
