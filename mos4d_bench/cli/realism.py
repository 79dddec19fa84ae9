"""``realism``: how a dataset compares with another one or with SemanticKITTI's published statistics."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.console import Console

from mos4d_bench.cli.app import app
from mos4d_bench.cli.common import fail, parse_frames
from mos4d_bench.datasets import DATASETS

console = Console(stderr=True, soft_wrap=True)


@app.command()
def realism(
    root: Path = typer.Argument(..., help="Dataset root (holding sequences/), or a synthetic name with -f synthetic."),
    sequence: str = typer.Option("08", "--sequence", "-s", help="Sequence id; a comma-separated list pools sequences."),
    format: str = typer.Option("semantickitti", "--format", "-f", help=f"One of: {', '.join(DATASETS)}."),
    frames: str | None = typer.Option(None, help="Frame range START:STOP (stop exclusive)."),
    against: list[str] | None = typer.Option(
        None, help="Compare with ROOT2 (another dataset root) or 'semantickitti-published'; repeatable."),
    sequence2: str | None = typer.Option(None, help="Sequence(s) of the --against roots (default: --sequence)."),
    format2: str | None = typer.Option(None, help="Format of the --against roots (default: --format)."),
    preset: str | None = typer.Option(None, help="-f synthetic: the cached preset (default, tiny, kitti-like)."),
    title: str | None = typer.Option(None, help="Column title of ROOT (default: its path and sequence)."),
    out: Path | None = typer.Option(None, "--out", "-o", help="Write realism.json, realism.md and the plots here."),
    as_markdown: bool = typer.Option(False, "--markdown", help="Print the Markdown table instead of a rich table."),
    as_json: bool = typer.Option(False, "--json", help="Print the summaries as one JSON object."),
) -> None:
    """Points per scan, range, height, ground roughness, remission, elevation, class mix, movers, ego motion."""
    from mos4d_bench.realism import Column, markdown, measure_dataset, published_summary
    from mos4d_bench.realism.published import PUBLISHED
    from mos4d_bench.realism.table import rich_table

    columns: list[Column] = []
    try:
        window = parse_frames(frames)
        reader = {"preset": preset} if preset else {}
        columns.append(Column(title or f"{root} {sequence}", measure_dataset(root, sequence, format, window, **reader)))
        for other in against or []:
            if other in PUBLISHED:
                columns.append(Column("SemanticKITTI (published)", published_summary(other), published=True))
            else:
                seq2 = sequence2 or sequence
                columns.append(Column(f"{other} {seq2}", measure_dataset(other, seq2, format2 or format, window)))
    except (ValueError, OSError) as exc:  # a bad root, sequence or file: the message names it
        fail(str(exc))
    text = markdown(columns)
    if out is not None:
        from mos4d_bench.realism.plots import write_all

        out.mkdir(parents=True, exist_ok=True)
        (out / "realism.json").write_text(json.dumps({c.title: c.summary for c in columns}, indent=1) + "\n")
        (out / "realism.md").write_text(text)
        for path in [out / "realism.json", out / "realism.md", *write_all(columns, out)]:
            console.print(f"wrote {path}")
    if as_json:
        lean = {c.title: {k: v for k, v in c.summary.items() if k != "histograms"} for c in columns}
        print(json.dumps(lean, indent=1))
    elif as_markdown:
        print(text, end="")
    else:
        Console(width=200).print(rich_table(columns))
