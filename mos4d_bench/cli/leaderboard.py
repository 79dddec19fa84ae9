"""``leaderboard``: run (or gather) the chosen suites and write ``leaderboard/``: tables, provenance, plots, claims."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from mos4d_bench.cli.app import app
from mos4d_bench.cli.common import user_errors


@app.command("leaderboard")
@user_errors
def leaderboard_command(
    suites: str | None = typer.Option(None, "--suites", "-s",
                                      help="Comma-separated suite names or files "
                                           "(default: every suite whose [report] says leaderboard = true)."),
    out: Path = typer.Option(Path("leaderboard"), "--out", "-o", help="Where the tables, plots and index go."),
    runs: Path = typer.Option(Path("runs/leaderboard"), "--runs", help="Where each suite runs (RUNS/NAME; resumable)."),
    suites_dir: Path | None = typer.Option(None, "--suites-dir", help="Where the default suites are found "
                                           "(default: the repository's suites/)."),
    gather_only: bool = typer.Option(False, "--gather-only", help="Run nothing: read what earlier runs in RUNS wrote."),
    check: bool = typer.Option(False, "--check",
                               help="Run nothing, write nothing: "
                                    "exit 1 when a committed table in OUT has a stale or missing cell."),
    only_stale: bool = typer.Option(False, "--only-stale",
                                    help="Run only the cells --check names (stale or missing); take every current "
                                         "cell from OUT's committed table and per-scan counts instead of running it. "
                                         "Without it every cell runs, which is what reproducing a table means."),
    data: Path | None = typer.Option(None, "--data", "-d", help="Override the suites' dataset root."),
    jobs: int = typer.Option(1, "--jobs", "-j",
                             help="Parallel processes (local backend): every sequence of every cell is one task."),
    backend: str = typer.Option("local", "--backend", help="local or ray."),
    address: str | None = typer.Option(None, "--address", help="Ray cluster address."),
    train_missing: bool = typer.Option(False, "--train-missing",
                                       help="Train the models the suites need that have no weights."),
    readme: Path | None = typer.Option(None, "--readme",
                                       help="Also refresh this Markdown file's tables copied from OUT "
                                            "(each introduced by 'copied from [..](OUT/NAME.md)').",
                                       file_okay=True, dir_okay=False),
) -> None:
    """Regenerate the leaderboard: each suite's CSV and Markdown (with provenance), plots, claims and an index."""
    from mos4d_bench.report.check import check as check_tables
    from mos4d_bench.report.leaderboard import build
    from mos4d_bench.suites.backends import make_backend

    err = Console(stderr=True, soft_wrap=True)
    names = [s.strip() for s in suites.split(",") if s.strip()] if suites else None
    if check:
        if not out.is_dir():  # not a leaderboard without tables: a wrong folder (or the wrong working directory)
            raise ValueError(f"{out}: no such leaderboard folder (give --out, or run from the repository root)")
        problems = check_tables(out, names, suites_dir)
        for line in problems:
            typer.echo(line)
        typer.echo(f"{len(problems)} stale or missing cell(s) in {out}" if problems
                   else f"every table in {out} is current")
        raise typer.Exit(1 if problems else 0)
    chosen = backend if backend == "local" else make_backend(backend, address=address)
    options = {} if gather_only else {"jobs": jobs, "backend": chosen, "train_missing": train_missing}
    written = build(names, out=out, runs=runs, run=not gather_only, data=data, suites_folder=suites_dir, readme=readme,
                    only_stale=only_stale, on_suite=lambda name: err.print(f"[cyan]suite {name}[/cyan]"),
                    on_note=err.print, **options)
    for path in written:
        typer.echo(str(path))
