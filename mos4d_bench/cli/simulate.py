"""``simulate`` and ``sim-preview``: write the synthetic world as SemanticKITTI, and look at it."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from mos4d_bench.cli.app import app
from mos4d_bench.cli.common import fail, sequence_ids, user_errors

console = Console(stderr=True)


def _realism_table(title: str, realism: dict) -> Table:
    table = Table(title=title, title_justify="left", show_header=False)
    for key, value in realism.items():
        table.add_row(key, json.dumps(value) if isinstance(value, dict) else str(value))
    return table


@app.command()
@user_errors
def simulate(
    out: Path = typer.Argument(..., help="Dataset root to write (OUT/sequences/XX/...)."),
    domain: str = typer.Option("urban", help="World domain: urban (KITTI-like) or park (Apollo-like)."),
    sensor: str = typer.Option("hdl64", help="Sensor profile: hdl64, hdl32 (nuScenes), vlp16 or os128."),
    sequences: str = typer.Option("00", help="Comma-separated sequence ids, e.g. 00,01; A-B is a range (11-58)."),
    scans: int = typer.Option(200, help="Scans per sequence."),
    seed: int = typer.Option(0, help="Seed; the same seed and options give byte-identical files."),
    azimuth: int | None = typer.Option(2048, help="Azimuth steps per revolution (0: the profile's native count)."),
    pose_noise: bool = typer.Option(False, "--pose-noise",
                                    help="Write odometry-like poses (drift + jitter) instead of ground truth."),
    agent_density: float = typer.Option(1.0, help="Multiplies the number of moving agents."),
    traffic: str = typer.Option("rich", help="Traffic preset: rich (dense, for training signal) or kitti-like "
                                "(SemanticKITTI's moving share; the ego drives most of the time)."),
    caster: str = typer.Option("embree", help="Ray-casting engine: embree or warp."),
    preview: bool = typer.Option(False, "--preview",
                                 help="Also write OUT/preview/: a BEV PNG and a rerun recording per sequence."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar."),
) -> None:
    """Simulate a LiDAR driving through procedural streets; write it in the SemanticKITTI layout."""
    from mos4d_bench.datasets import open_sequence
    from mos4d_bench.sim import simulate as run_simulation
    from mos4d_bench.sim.domains import get_domain, get_traffic
    from mos4d_bench.sim.raycast import CASTERS
    from mos4d_bench.sim.sensor import sensor_profile

    # Every setting is checked before anything is simulated; @user_errors makes a bad one one line, exit 2.
    ids = sequence_ids(sequences)
    get_domain(domain)
    get_traffic(traffic)
    sensor_profile(sensor, azimuth or None)
    if caster not in CASTERS:
        raise ValueError(f"unknown caster {caster!r}; known: {', '.join(CASTERS)}")
    if scans < 1 or agent_density < 0 or not ids:
        raise ValueError("need --scans >= 1, --agent-density >= 0 and at least one sequence id")
    root = run_simulation(out, domain=domain, sensor=sensor, sequences=ids, n_scans=scans, seed=seed,
                          azimuth=azimuth or None, pose_noise=pose_noise, agent_density=agent_density,
                          progress=not quiet, caster=caster, traffic=traffic)
    for seq_id in ids:
        seq = open_sequence(root, seq_id)
        console.print(_realism_table(f"sequence {seq.name}: {domain}, {sensor}", seq.provenance["meta"]["realism"]))
        if preview:
            for path in write_preview(seq, root / "preview"):
                console.print(f"wrote {path}")
    print(root)


def write_preview(seq, folder: Path, scans: list[int] | None = None) -> list[Path]:
    """``folder/bev_XX.png`` and ``folder/scans_XX.rrd`` for one sequence."""
    from mos4d_bench.sim.preview import bev_png, rerun_recording

    bev = bev_png(seq, folder / f"bev_{seq.name}.png", scans=scans)
    rrd = rerun_recording(seq, folder / f"scans_{seq.name}.rrd", scans=scans[:10] if scans else None)
    return [bev, rrd]


@app.command("sim-preview")
@user_errors
def sim_preview(
    root: Path = typer.Argument(..., help="A simulated dataset root (or any labelled SemanticKITTI root)."),
    sequence: str = typer.Option("00", "--sequence", "-s", help="Sequence id."),
    out: Path | None = typer.Option(None, "--out", "-o", help="Output folder (default ROOT/preview)."),
    scans: str | None = typer.Option(None, help="Comma-separated scan indices to show "
                                     "(default: 8 spread over the sequence)."),
) -> None:
    """A bird's-eye-view PNG and a rerun recording of a few scans, coloured by label (moving red)."""
    from mos4d_bench.datasets import open_sequence

    seq = open_sequence(root, sequence)
    if not seq.has_labels:
        fail(f"{root} sequence {sequence} has no labels to colour by")
    chosen = [int(s) for s in scans.split(",")] if scans else None
    for path in write_preview(seq, out or Path(root) / "preview", chosen):
        print(path)
