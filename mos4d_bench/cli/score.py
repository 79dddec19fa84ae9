"""``score``: official-format prediction folders, scored exactly as semantic-kitti-api's evaluate_mos.py."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.table import Table

from mos4d_bench.cli.app import app
from mos4d_bench.cli.common import parse_frames, sequence_ids, table_console, user_errors


@app.command()
@user_errors
def score(
    data: Path = typer.Option(..., "--data", "-d", help="Dataset root (holding sequences/XX/labels)."),
    predictions: Path = typer.Option(..., "--predictions", "-p",
                                     help="Prediction root (holding sequences/XX/predictions)."),
    sequences: str = typer.Option(..., "--sequences", "-s",
                                  help="Comma-separated sequence ids, e.g. 08 or 00,01; A-B is a range (00-10)."),
    format: str = typer.Option("semantickitti", "--format", "-f",
                               help="semantickitti (the evaluate_mos config) or apollo."),
    frames: str | None = typer.Option(None, help="Score only frames START:STOP (stop exclusive), "
                                                 "e.g. what `run --frames` exported."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object (total under `iou`)."),
) -> None:
    """TP, FP, FN and IoU of the moving class per sequence and in total; errors on missing, extra or
    wrong-length files."""
    from mos4d_bench.scoring.official import score_predictions

    names = sequence_ids(sequences)
    result = score_predictions(data, predictions, names, format=format, frames=parse_frames(frames))
    if as_json:
        print(json.dumps(result, indent=2))
        return
    table = Table(title=f"IoU_MOS of {predictions}", title_justify="left")
    for col in ("sequence", "scans", "TP", "FP", "FN", "IoU"):
        table.add_column(col, justify="right")
    for s in result["sequences"]:
        table.add_row(s["sequence"], str(s["n_scans"]), str(s["tp"]), str(s["fp"]), str(s["fn"]), f"{s['iou']:.4f}")
    table.add_row("total", str(result["n_scans"]), str(result["tp"]), str(result["fp"]), str(result["fn"]),
                  f"{result['iou']:.4f}", style="bold")
    table_console().print(table)
