"""``list`` and ``info``: what is registered, and what a sequence holds."""

from __future__ import annotations

import json

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from mos4d_bench.cli.app import app
from mos4d_bench.cli.common import (
    DATA_HELP,
    FORMAT_HELP,
    POSES_HELP,
    open_data,
    print_whole,
    reader_options,
    user_errors,
)
from mos4d_bench.datasets import available_datasets
from mos4d_bench.method import available_methods
from mos4d_bench.suites.files import suites_dir

console = Console()


def from_weights(name: str) -> str:
    """The settings a method with default parameters takes from its weights (``describe`` has them all)."""
    from mos4d_bench.method import make_method
    from mos4d_bench.weights import WeightsError

    try:
        method = make_method(name)
    except WeightsError as exc:  # its default weights are missing or unreadable
        return f"(weights: {type(exc).__name__})"
    except ValueError:  # it cannot run without parameters (predictions: dir=...): nothing to read from weights
        return "- (needs parameters: mos4d-bench describe NAME)"
    except Exception as exc:  # an optional package is missing: say so in one cell
        return f"({type(exc).__name__})"
    keys = [k for k, v in method.param_sources().items() if v == "weights" and not k.startswith("weights_")]
    return ", ".join(k for k in keys if k not in ("variant", "mean", "std")) or "-"


@app.command("list")
@user_errors
def list_registered() -> None:
    """Print the registered datasets, methods, suites and the synthetic benchmark names."""
    from mos4d_bench.datasets.synthetic import names

    synthetic = {name: "cached" if _cached(name) else "built on first use" for name in names()}
    for title, entries in (
        ("datasets (--format)", available_datasets()),
        ("synthetic benchmarks (--data NAME)", synthetic),
        ("methods (--method NAME:k=v,...)", available_methods()),
        ("suites", {p.stem: str(p) for p in sorted(suites_dir().glob("*.toml"))}),
    ):
        table = Table(title=title, title_justify="left")
        table.add_column("name")
        table.add_column("entry")
        methods = title.startswith("methods")
        if methods:
            table.add_column("settings from weights (mos4d-bench describe NAME)")
        for name, target in entries.items():
            table.add_row(name, target, *([from_weights(name)] if methods else []))
        print_whole(table)  # in a pipe every name and entry whole, never cut to 80 columns


def _cached(name: str) -> bool:
    from mos4d_bench.datasets.synthetic import COMPLETE, cached_root, parse_name

    preset, domain, sensor = parse_name(name)
    return (cached_root(domain, sensor or "hdl64", preset or "default") / COMPLETE).is_file()


@app.command()
@user_errors
def info(
    root: str = typer.Argument(..., help=DATA_HELP),
    sequence: str = typer.Option("00", "--sequence", "-s", help="Sequence id."),
    format: str = typer.Option("semantickitti", "--format", "-f", help=FORMAT_HELP),
    frames: str | None = typer.Option(None, help="Frame range START:STOP (stop exclusive)."),
    poses: str = typer.Option("file", "--poses", help=POSES_HELP),
    topic: str | None = typer.Option(None, "--topic", help="rosbag: the PointCloud2 topic (when the bag has several)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of a table."),
) -> None:
    """Scan count, points per scan, label counts, pose source and time span of a sequence."""
    seq = open_data(root, sequence, format, frames, poses=poses, **reader_options(topic))
    stats = sequence_stats(seq)
    if as_json:
        print(json.dumps(stats, indent=2, default=str))
        return
    table = Table(title=f"{format} {root} sequence {seq.name}", title_justify="left", show_header=False)
    for key, value in stats.items():
        table.add_row(key, json.dumps(value, default=str) if isinstance(value, (dict, list)) else str(value))
    console.print(table)


def sequence_stats(seq) -> dict:
    """Read every scan once and summarise it."""
    counts = []
    labels = np.zeros(3, dtype=np.int64)  # ignored, static, moving
    realism = None
    for scan in seq:
        counts.append(len(scan))
        if scan.labels is not None:
            labels += np.bincount(scan.labels.astype(np.int64) + 1, minlength=3)[:3]
        # Simulator ground truth (per-point speed and agent class): movers per class, slow movers.
        if scan.semantic is not None and "speed" in scan.extras and "agent_class" in scan.extras:
            if realism is None:
                from mos4d_bench.sim.stats import RealismStats

                realism = RealismStats()
            realism.add(scan.semantic, scan.instance, scan.extras["speed"], scan.extras["agent_class"])
    counts = np.array(counts)
    stats = {
        "scans": len(seq),
        "frames": seq.provenance["frames"],
        "points_per_scan": {"min": int(counts.min()), "median": float(np.median(counts)), "max": int(counts.max())},
        "time_span_s": float(seq.timestamps[-1] - seq.timestamps[0]),
        "scan_period_s": seq.scan_period,
        "pose_source": seq.provenance.get("pose_source"),
        "time_source": seq.provenance.get("time_source"),
    }
    if seq.has_labels:
        n_labeled = int(labels[1] + labels[2])
        stats["labels"] = {"ignored": int(labels[0]), "static": int(labels[1]), "moving": int(labels[2]),
                           "moving_fraction_of_labeled": float(labels[2] / n_labeled) if n_labeled else 0.0}
    if realism is not None:
        stats["realism"] = realism.summary()
    meta = seq.provenance.get("meta")
    if meta:
        stats["simulation"] = {k: meta[k] for k in ("domain", "sensor", "seed", "azimuth", "pose_source") if k in meta}
    return stats
