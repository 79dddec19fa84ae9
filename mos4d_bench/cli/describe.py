"""``describe``: a method's effective settings and where each came from."""

from __future__ import annotations

import json
from typing import Any

import typer
from rich.console import Console
from rich.table import Table

from mos4d_bench.cli.app import app
from mos4d_bench.cli.common import fail


def settings_with_sources(spec: str) -> tuple[Any, list[dict[str, Any]]]:
    """The method built from ``spec`` and one row per parameter: name, value, source.

    A source is ``user`` (the spec), ``weights`` (stored with the weights), ``default`` (the
    method's own), or ``sequence`` (set from the sequence's sensor when a run starts). Methods
    that do not report sources get ``user`` for what the spec names and ``default`` otherwise.
    """
    from mos4d_bench.method import make_method, parse_spec

    _, given = parse_spec(spec)
    method = make_method(spec)
    sources = method.param_sources()
    rows = [{"name": key, "value": value, "source": sources.get(key) or ("user" if key in given else "default")}
            for key, value in method.params().items()]
    return method, rows


@app.command()
def describe(
    spec: str = typer.Argument(..., help="NAME[:k=v,...], e.g. mos4d or lmnet:weights=model_salsanext_residual_8."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of a table."),
) -> None:
    """Print a method's effective settings and the source of each (user, weights, default, sequence)."""
    try:
        method, rows = settings_with_sources(spec)
    except ValueError as exc:  # bad parameters, unreadable or contradicting weights: one line
        fail(str(exc))
    extra = {"horizon": int(method.horizon), "needs_poses": bool(method.needs_poses), "oracle": bool(method.oracle)}
    shipped = type(method).shipped()
    if as_json:
        print(json.dumps({"method": method.name, "settings": rows, **extra, "shipped_weights": shipped}, indent=2,
                         default=str))
        return
    table = Table(title=f"{method.name}: effective settings", title_justify="left")
    for column in ("parameter", "value", "source"):
        table.add_column(column)
    for row in rows:
        value = row["value"]
        text = json.dumps(value, default=str) if isinstance(value, (list, dict)) else str(value)
        table.add_row(row["name"], text, row["source"])
    console = Console(soft_wrap=True)
    console.print(table)
    console.print(", ".join(f"{k} {v}" for k, v in extra.items()))
    if shipped:
        console.print(f"shipped weights (weights=NAME takes each by name or stem): {', '.join(shipped)}")
