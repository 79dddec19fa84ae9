"""What every command shares: one clear line for bad input, frame ranges, plain warnings."""

from __future__ import annotations

import functools
import os
import sys
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

# Bad input (a missing file, a malformed value, an unknown name, a missing optional package):
# one line and exit 2. Anything else is a bug and keeps its traceback.
USER_ERRORS = (ValueError, OSError, ImportError)

err = Console(stderr=True, soft_wrap=True)


def fail(message: str) -> NoReturn:
    """Print ``error: message`` on stderr and exit 2."""
    err.print(f"[red]error:[/red] {escape(message)}")
    raise typer.Exit(2)


def user_errors(command: Callable[..., Any]) -> Callable[..., Any]:
    """Turn bad input raised inside ``command`` into one line and exit 2 (``MOS4D_BENCH_TRACEBACK=1`` re-raises)."""

    @functools.wraps(command)
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        try:
            with warnings.catch_warnings():
                # At the command line a warning is one line, not a source excerpt.
                warnings.simplefilter("default")
                warnings.showwarning = _one_line_warning
                return command(*args, **kwargs)
        except USER_ERRORS as exc:
            if os.environ.get("MOS4D_BENCH_TRACEBACK"):
                raise
            text = str(exc) if not isinstance(exc, KeyError) else f"missing {exc}"
            fail(text or type(exc).__name__)

    return wrapped


def table_console() -> Console:
    """The console tables print on: a terminal's own width; piped or redirected, wide enough for a whole row.

    Rich gives a non-terminal 80 columns, which cut a leaderboard's headers to ``iou_f…`` in a CI log or a
    file; ``COLUMNS`` still wins where it is set.
    """
    console = Console()
    if console.is_terminal or "COLUMNS" in os.environ:
        return console
    return Console(width=200)


def print_whole(table: Table) -> None:
    """Print a table on a terminal at its width; piped or redirected, as wide as its longest row.

    A name cut to ``mos4d_bench.baselines.triv…`` is of no use in a pipe (``mos4d-bench list | grep``),
    and no fixed width is wide enough for every entry; ``COLUMNS`` still wins where it is set.
    """
    console = table_console()
    if not console.is_terminal and "COLUMNS" not in os.environ:
        console = Console(width=max(80, Console(width=10_000).measure(table).maximum))
    console.print(table)


def sequence_ids(text: str) -> list[str]:
    """Comma-separated sequence ids, where ``A-B`` (digits) is every id from A to B, as wide as A.

    >>> sequence_ids("00, 01,08"), sequence_ids("11-14,20"), sequence_ids("8-10")
    (['00', '01', '08'], ['11', '12', '13', '14', '20'], ['8', '9', '10'])
    """
    ids: list[str] = []
    for item in (s.strip() for s in text.split(",")):
        first, dash, last = item.partition("-")
        if dash and first.isdigit() and last.isdigit():
            if int(last) < int(first):
                raise ValueError(f"sequence range {item!r} runs backwards")
            ids += [f"{i:0{len(first)}d}" for i in range(int(first), int(last) + 1)]
        elif item:
            ids.append(item)
    return ids


def parse_frames(text: str | None) -> tuple[int | None, int | None] | None:
    """``"a:b"`` -> (a, b), either side optional; None stays None."""
    if not text:
        return None
    start, sep, stop = text.partition(":")
    try:
        if not sep:
            raise ValueError
        return (int(start) if start else None, int(stop) if stop else None)
    except ValueError:
        raise typer.BadParameter(f"frames must look like START:STOP (integers, either may be left out), got {text!r}") \
            from None


POSES_HELP = ("Pose source: file (the format's own), kiss-icp (estimated, cached), identity (none), "
              "or a KITTI poses file.")


def reader_options(topic: str | None = None) -> dict:
    """Reader keyword arguments from the CLI flags that were given."""
    return {"topic": topic} if topic else {}


DATA_HELP = ("Dataset root (the folder holding sequences/), or a synthetic benchmark name: default, tiny, "
             "urban, park, park-vlp16, tiny-park, ... (built once and cached; see `mos4d-bench list`).")
FORMAT_HELP = "Dataset format (see `mos4d-bench list`); a synthetic name as --data implies synthetic."


def open_data(root: str | Path, sequence: str, format: str = "semantickitti", frames: str | None = None,
              **options: Any) -> Any:
    """``open_sequence`` for a command: ``--data tiny`` (no such folder) means the synthetic benchmark of that name."""
    from mos4d_bench.datasets import open_sequence
    from mos4d_bench.datasets.synthetic import parse_name

    if format == "semantickitti" and not Path(root).exists() and parse_name(str(root)) is not None:
        format = "synthetic"
    return open_sequence(root, sequence, format=format, frames=parse_frames(frames), **options)


def _one_line_warning(message: Any, category: type, filename: str, lineno: int, file: Any = None,
                      line: str | None = None) -> None:
    print(f"warning: {message}", file=file or sys.stderr)

