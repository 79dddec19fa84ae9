"""``map``: a run's cleaned static map, scored as DynamicMap_Benchmark scores map cleaners;
``export-dynamicmap``: any sequence in DynamicMap_Benchmark's layout (docs/maps.md)."""

from __future__ import annotations

from pathlib import Path

import typer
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
from mos4d_bench.progress import Progress

SHOWN = ("SA", "DA", "AA", "HA", "n_gt_points", "n_gt_static", "n_gt_dynamic", "n_cleaned_points",
         "n_accumulated_points", "n_dropped_as_moving", "match_m", "voxel_m")


def metrics_table(metrics: dict, title: str) -> Table:
    table = Table(title=title, title_justify="left", show_header=False)
    for key in SHOWN:
        value = metrics.get(key)
        text = "n/a" if value is None else f"{value:.2f}" if isinstance(value, float) else str(value)
        table.add_row(key + (" [%]" if key in ("SA", "DA", "AA", "HA") else ""), text)
    return table


@app.command("map")
@user_errors
def map_command(
    run: Path = typer.Argument(..., help="A `mos4d-bench run ... --export-predictions` folder (or a suite's seq_* "
                               "folder)."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder (laid out as a DynamicMap_Benchmark sequence)."),
    voxel: float | None = typer.Option(None, "--voxel", help="Downsample both maps with a voxel grid of this side "
                                       "(m), each scan and then each map, as DynamicMap's extract_gtcloud can "
                                       "(its tables keep every point). Default: no downsampling."),
    match: float | None = typer.Option(None, "--match", help="A ground-truth point counts as kept when a cleaned-"
                                       "map point lies this close (m). Default 0.05 (DynamicMap's), or half "
                                       "the voxel with --voxel."),
    max_range: float | None = typer.Option(None, "--max-range", help="Only points closer to the sensor go into "
                                           "the maps (m; DynamicMap cuts SemanticKITTI at 50). Default: all."),
    ply: bool = typer.Option(False, "--ply", help="Also write .ply copies of the maps."),
    dynamicmap: bool = typer.Option(False, "--dynamicmap", help="Also write the scans as pcd/NNNNNN.pcd and "
                                    "raw_map.pcd: a complete DynamicMap_Benchmark folder for its own methods."),
) -> None:
    """A run's cleaned static map (its moving points dropped) and ground-truth map, scored SA/DA/AA/HA."""
    from mos4d_bench.maps.clean import METRICS, clean_run
    from mos4d_bench.maps.runs import open_run

    folder = open_run(run)  # a folder that is no such run fails here, before the bar starts
    with Progress(len(folder.sequence), f"map of {run}") as bar:
        metrics = clean_run(folder, out, voxel=voxel, match=match, max_range=max_range, ply=ply, dynamicmap=dynamicmap,
                            on_scan=lambda done, total: bar.update(done))
    method = (metrics.get("method") or {}).get("name", "?")
    console = table_console()
    console.print(metrics_table(metrics, f"{method} as a map cleaner"))
    console.print(f"wrote {out / METRICS} and the maps beside it")


@app.command("export-dynamicmap")
@user_errors
def export_dynamicmap(
    data: str = typer.Option(..., "--data", "-d", help=DATA_HELP),
    sequence: str = typer.Option("00", "--sequence", "-s", help="Sequence id."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder: pcd/NNNNNN.pcd, raw_map.pcd, gt_cloud.pcd."),
    format: str = typer.Option("semantickitti", "--format", "-f", help=FORMAT_HELP),
    frames: str | None = typer.Option(None, help="Frame range START:STOP (stop exclusive)."),
    poses: str = typer.Option("file", "--poses", help=POSES_HELP),
    topic: str | None = typer.Option(None, "--topic", help="rosbag: the PointCloud2 topic (when the bag has several)."),
    max_range: float | None = typer.Option(None, "--max-range", help="Only points closer to the sensor (m; "
                                           "DynamicMap cuts SemanticKITTI at 50). Default: all."),
    voxel: float | None = typer.Option(None, "--voxel", help="Downsample raw_map.pcd and gt_cloud.pcd (not the "
                                       "scans) with a voxel grid of this side (m)."),
    ply: bool = typer.Option(False, "--ply", help="Also write .ply copies of the maps."),
) -> None:
    """Write a sequence in DynamicMap_Benchmark's layout, so its map cleaners run on this project's data."""
    from mos4d_bench.maps.clean import export_sequence

    seq = open_data(data, sequence, format, frames, poses=poses, **reader_options(topic))
    with Progress(len(seq), f"export {seq.name}") as bar:
        record = export_sequence(seq, out, max_range=max_range, voxel=voxel, ply=ply,
                                 on_scan=lambda done, total: bar.update(done))
    table = Table(title=f"{seq.provenance['format']} {seq.name}", title_justify="left", show_header=False)
    for key in ("n_scans", "n_raw_points", "n_gt_points", "n_ignored_points"):
        table.add_row(key, str(record[key]))
    for key, path in record["files"].items():
        table.add_row(key, str(Path(out) / path))
    table_console().print(table)
