"""``demo``: the README's one command. A small synthetic sequence, every available method, a leaderboard."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from mos4d_bench.cli.app import app
from mos4d_bench.cli.common import table_console, user_errors
from mos4d_bench.cli.suite import leaderboard_table, run_with_progress


def demo_dataset(preset: str = "tiny") -> Path:
    """The embedded default: a small synthetic urban sequence, built once and cached."""
    try:
        from mos4d_bench.datasets.synthetic import default_root
    except ImportError as exc:
        raise ImportError(f"the synthetic world is not available in this install ({exc}); "
                          "run `mos4d-bench suite ... --data ROOT` on a dataset instead") from None
    return Path(default_root(domain="urban", sensor="hdl64", preset=preset))


def demo_methods(console: Console) -> list[dict]:
    """Every registered method that can run here (oracles included, and marked), in registry order."""
    from mos4d_bench.checks import method_availability
    from mos4d_bench.method import available_methods

    chosen = []
    for name in available_methods():
        ok, reason = method_availability(name)
        if ok:
            chosen.append({"name": name})
        else:
            console.print(f"[yellow]skipping {name}: {reason}[/yellow]")
    return chosen


@app.command()
@user_errors
def demo(
    out: Path = typer.Option(Path("runs/demo"), "--out", "-o", help="Output folder."),
    preset: str = typer.Option("tiny", help="Size preset of the synthetic sequence."),
    rerun: bool = typer.Option(True, "--rerun/--no-rerun", help="Write OUT/demo.rrd with every method's scans."),
    rerun_spawn: bool = typer.Option(False, "--rerun-spawn", help="Also stream to a live rerun viewer."),
    methods: str | None = typer.Option(None, help="Comma-separated method names (default: every available one)."),
) -> None:
    """Build (once, cached) a small synthetic sequence, run every available method, print the leaderboard."""
    from mos4d_bench.datasets.synthetic import SPLITS
    from mos4d_bench.suites.schema import parse_suite
    from mos4d_bench.viz import make_logger

    console = Console(stderr=True)
    root = demo_dataset(preset)
    # Held-out data only: the shipped weights were trained on the train split and chosen on val.
    sequences = [SPLITS["test"][0]]
    chosen = [{"name": n.strip()} for n in methods.split(",")] if methods else demo_methods(console)
    suite = parse_suite({"name": "demo", "version": 1,
                         "dataset": {"format": "semantickitti", "root": str(root), "sequences": sequences},
                         "methods": chosen})
    logger = make_logger(out / "demo.rrd" if rerun else None, spawn=rerun_spawn)
    try:
        board = run_with_progress(suite, out, None, 1, logger if logger.enabled else None, log_runs=True, force=True)
    finally:
        logger.close()
    split = (f"test split; the shipped weights were trained on {', '.join(SPLITS['train'])} and chosen on "
             f"{', '.join(SPLITS['val'])}")
    title = f"demo: synthetic urban {preset}, sequence {sequences[0]} ({split})"
    table_console().print(leaderboard_table(board, title))
    console.print(f"wrote {out / 'leaderboard.md'}" + (f" and {out / 'demo.rrd'}" if rerun else ""))
