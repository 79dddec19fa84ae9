"""``leaderboard``: run (or gather) the chosen suites and write ``leaderboard/``: tables, provenance, plots, claims."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from mos4d_bench.cli.app import app
from mos4d_bench.cli.common import sequence_ids, user_errors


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
                               help="Run nothing, write nothing: exit 1 when a cell of a committed table in OUT is not "
                                    "current, saying for each whether to revalidate or re-run it."),
    only_stale: bool = typer.Option(False, "--only-stale",
                                    help="Run only the cells --check names (stale or missing); take every current "
                                         "cell from OUT's committed table and per-scan counts instead of running it. "
                                         "Without it every cell runs, which is what reproducing a table means."),
    revalidate: bool = typer.Option(False, "--revalidate",
                                    help="Run a probe of the scans of every committed cell whose code alone changed "
                                         "(not its weights, parameters or scans); identical per-scan counts make "
                                         "it current, any difference leaves it stale for a full run (exit 1). "
                                         "The committed sequences of unfinished cells (NAME.partial/) are probed "
                                         "the same way, one by one."),
    data: Path | None = typer.Option(None, "--data", "-d", help="Override the suites' dataset root."),
    cells: str | None = typer.Option(None, "--cells", help="Run only these cells (ids or shell patterns, comma-"
                                                           "separated); the others keep what RUNS or OUT holds."),
    sequences: str | None = typer.Option(None, "--sequences",
                                         help="Run only these sequences of each cell (11,12 or 11-30); with "
                                              "--only-stale the ones committed in OUT/NAME.partial/ are taken "
                                              "back, so sittings and machines can each finish a share."),
    jobs: int = typer.Option(1, "--jobs", "-j",
                             help="Parallel processes (local backend): every sequence of every cell is one task."),
    backend: str = typer.Option("local", "--backend", help="local or ray."),
    address: str | None = typer.Option(None, "--address", help="Ray cluster address."),
    train_missing: bool = typer.Option(False, "--train-missing",
                                       help="Train the models the suites need that have no weights."),
    readme: list[Path] | None = typer.Option(None, "--readme",
                                             help="Also refresh this Markdown file's tables copied from OUT "
                                                  "(each introduced by 'copied from [..](OUT/NAME.md)'); repeat "
                                                  "it for several files (--readme README.md --readme "
                                                  "docs/leaderboard.md).",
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
        typer.echo(f"{len(problems)} cell(s) in {out} not current (each line says what fixes it)" if problems
                   else f"every table in {out} is current")
        raise typer.Exit(1 if problems else 0)
    if revalidate:
        from mos4d_bench.report.revalidation import revalidate as revalidate_tables

        if not out.is_dir():
            raise ValueError(f"{out}: no such leaderboard folder (give --out, or run from the repository root)")
        done = revalidate_tables(names, out=out, work=runs.parent / "revalidate", data=data,
                                 suites_folder=suites_dir, readme=readme, echo=typer.echo)
        for path in done.written:
            typer.echo(str(path))
        share = f"{done.steps / done.scans:.1%} of their scans" if done.scans else "nothing to probe"
        probed = done.sequences_current + done.sequences_differ
        held = (f"; {len(done.sequences_current)} committed sequence(s) of unfinished cells revalidated, "
                f"{len(done.sequences_differ)} differ") if probed else ""
        typer.echo(f"{len(done.current)} cell(s) revalidated, {len(done.differ)} differ{held}; the probes stepped "
                   f"{done.steps} scans ({share}), {done.cpu_s:.0f} s of method CPU time")
        raise typer.Exit(1 if done.differ or done.sequences_differ else 0)
    chosen = backend if backend == "local" else make_backend(backend, address=address)
    options = {} if gather_only else {"jobs": jobs, "backend": chosen, "train_missing": train_missing,
                                      "only": [c.strip() for c in cells.split(",") if c.strip()] if cells else None,
                                      "sequences": sequence_ids(sequences) if sequences else None}
    written = build(names, out=out, runs=runs, run=not gather_only, data=data, suites_folder=suites_dir, readme=readme,
                    only_stale=only_stale, on_suite=lambda name: err.print(f"[cyan]suite {name}[/cyan]"),
                    on_note=err.print, **options)
    for path in written:
        typer.echo(str(path))
