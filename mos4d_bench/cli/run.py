"""``run``: one method over one sequence, scored, with summary, per-scan table and optional rerun recording."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from mos4d_bench.cli.app import app
from mos4d_bench.cli.common import (
    DATA_HELP,
    FORMAT_HELP,
    POSES_HELP,
    open_data,
    reader_options,
    table_console,
    user_errors,
)
from mos4d_bench.datasets.poses import describe
from mos4d_bench.progress import Progress

SHOWN = ("iou_final", "iou_online", "fp_static_share", "fp_static_share_online", "precision", "recall", "f1",
         "latency_ms_p50", "latency_ms_p99", "hz", "n_scans", "n_labeled_scans", "peak_rss_mb")


def summary_table(summary: dict, title: str) -> Table:
    table = Table(title=title, title_justify="left", show_header=False)
    method = summary["method"]
    table.add_row("method", method["name"] + (" (oracle)" if method["oracle"] else ""))
    table.add_row("params", str(method["params"]))
    table.add_row("poses", describe((summary.get("dataset") or {}).get("pose_source")))
    for key in SHOWN:
        value = summary.get(key)
        if value is None and key.startswith(("iou", "fp_static", "precision", "recall", "f1")):
            value = "n/a (no labelled scans)"
        elif value is None and key.startswith(("latency", "hz")):  # imported labels: computed elsewhere
            value = "not measured" if not method.get("timed", True) else "n/a (no timed step)"
        ci = summary.get(f"{key}_ci")
        text = f"{value:.4f}" if isinstance(value, float) else str(value)
        if isinstance(value, float) and ci and None not in ci:
            text += f" [{ci[0]:.4f}, {ci[1]:.4f}]"
        table.add_row(key, text)
        if key == "latency_ms_p99" and summary.get("latency_parts_ms"):  # the method's own split of a step
            parts = ", ".join(f"{k.removesuffix('_ms')} {v:.1f}" for k, v in summary["latency_parts_ms"].items())
            table.add_row("latency parts (mean ms)", parts)
    return table


@app.command()
@user_errors
def run(
    method: str = typer.Option(..., "--method", "-m",
                               help="NAME[:k=v,...], e.g. random:p=0.1 (see `mos4d-bench list`)."),
    data: str = typer.Option(..., "--data", "-d", help=DATA_HELP),
    sequence: str = typer.Option("00", "--sequence", "-s", help="Sequence id."),
    format: str = typer.Option("semantickitti", "--format", "-f", help=FORMAT_HELP),
    frames: str | None = typer.Option(None, help="Frame range START:STOP (stop exclusive)."),
    poses: str = typer.Option("file", "--poses", help=POSES_HELP),
    topic: str | None = typer.Option(None, "--topic", help="rosbag: the PointCloud2 topic (when the bag has several)."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder for summary.json and per_scan.csv."),
    export_predictions: bool = typer.Option(False, "--export-predictions",
                                            help="Also write DIR/predictions/ in the official layout."),
    rerun: Path | None = typer.Option(None, "--rerun", help="Record every scan to this .rrd file."),
    rerun_spawn: bool = typer.Option(False, "--rerun-spawn", help="Stream to a live rerun viewer."),
    min_range: float = typer.Option(0.0, help="Evaluation range: nearest counted point (m)."),
    max_range: float = typer.Option(float("inf"), help="Evaluation range: points at or beyond this (m) do not count."),
    seed: int = typer.Option(0, help="Seed of Python, NumPy and torch."),
    plot: bool = typer.Option(False, "--plot", help="Also write OUT/bev_errors.png (TP/FP/FN from above, final labels) "
                              "and OUT/iou_breakdown.png (IoU by range, speed, agent class)."),
    plot_scans: str | None = typer.Option(None, "--plot-scans", help="Scan indices for bev_errors.png, e.g. "
                                          "10,40,70 (implies --plot; default: three spread over the sequence)."),
) -> None:
    """Run a method over a sequence and score it (online and final IoU_MOS, latency, memory)."""
    from mos4d_bench.run_census import add_fp_shares
    from mos4d_bench.runner import run as run_sequence
    from mos4d_bench.scoring.census import CensusCapture
    from mos4d_bench.viz import make_logger
    from mos4d_bench.viz.run_plots import ScanCapture, spread_scans, write_run_plots

    seq = open_data(data, sequence, format, frames, poses=poses, **reader_options(topic))
    capture = None
    if plot or plot_scans:
        frames = list(seq.frames)
        scans = chosen_scans(plot_scans, frames) if plot_scans else spread_scans(frames)
        capture = ScanCapture(scans, min_range, max_range)
    census = CensusCapture(min_range, max_range, then=capture)
    logger = make_logger(rerun, spawn=rerun_spawn)
    try:
        with Progress(len(seq), f"{method} on {seq.name}") as bar:
            summary = run_sequence(method, seq, out=out, min_range=min_range, max_range=max_range,
                                   export_predictions=export_predictions, logger=logger, seed=seed,
                                   on_step=lambda done, total: bar.update(done), capture=census)
    finally:
        logger.close()
    summary = add_fp_shares(out, summary, census.rows)
    table_console().print(summary_table(summary, f"{seq.provenance['format']} {seq.name} -> {out}"))
    if capture is not None:
        for path in write_run_plots(summary, capture.done(), out):
            Console().print(f"wrote {path}")


def chosen_scans(text: str, frames: list[int]) -> list[int]:
    """``"10,40,70"`` -> [10, 40, 70], each one a scan index of the sequence."""
    try:
        wanted = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise typer.BadParameter(f"--plot-scans takes scan indices separated by commas, got {text!r}") from None
    missing = [v for v in wanted if v not in set(frames)]
    if missing or not wanted:
        span = f"{frames[0]}..{frames[-1]}" if frames else "none"
        raise ValueError(f"--plot-scans {text}: scan indices {missing or '(none given)'} are not in the sequence "
                         f"(its scan indices: {span})")
    return wanted
