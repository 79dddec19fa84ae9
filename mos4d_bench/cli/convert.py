"""``convert``: any readable source (a bag, a folder of clouds, HeLiMOS, nuScenes) into the SemanticKITTI layout.

Convert once, benchmark forever: the written sequence is a fixed, shareable benchmark sequence
that reads back with the same points, times, poses and labels as the source.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import typer
from rich.console import Console

from mos4d_bench.cli.app import app
from mos4d_bench.cli.common import POSES_HELP, fail, parse_frames, reader_options
from mos4d_bench.datasets import DATASETS, Sequence, open_sequence
from mos4d_bench.datasets.poses import describe
from mos4d_bench.datasets.writer import SequenceWriter

console = Console(stderr=True, soft_wrap=True)


def convert_sequence(seq: Sequence, out: Path, sequence: str, progress: bool = False) -> Path:
    """Write ``seq`` as ``OUT/sequences/SEQUENCE`` (written aside, then renamed: never half a sequence).

    Frames are renumbered from 0 (``meta.json`` keeps the source's); poses go to ``poses.txt`` in
    the LiDAR frame with an identity ``Tr`` in ``calib.txt`` (a LiDAR source has no camera);
    labels are written as raw semantic ids where the source has them (0, ignored, for its
    unlabelled scans), so the SemanticKITTI policy (0/1 ignored, > 250 moving) reads them back.
    """
    identity = (seq.provenance.get("pose_source") or {}).get("source") == "identity"
    if not seq.has_poses and not identity:  # identity: written as such, and read back as such
        raise ValueError(f"{seq.provenance.get('root')}: sequence {seq.name} has no poses; the SemanticKITTI layout "
                         "needs them: add --poses kiss-icp (or a poses file, or identity)")
    final = out / "sequences" / sequence
    if final.exists():
        raise ValueError(f"{final}: already exists; remove it or choose another --sequence")
    tmp_name = f".{sequence}.tmp-{os.getpid()}"
    record = seq.provenance.get("pose_source")
    try:
        with SequenceWriter(out, tmp_name, tr=np.eye(4), pose_source=describe(record)) as writer:
            indices = range(len(seq))
            if progress:
                from mos4d_bench.progress import track as progress_bar

                indices = progress_bar(indices, total=len(seq), description=f"convert {seq.name}")
            for i in indices:
                scan = seq[i]
                semantic = scan.semantic
                if semantic is None and seq.has_labels:  # an unlabelled scan of a labelled source: all ignored
                    semantic = np.zeros(len(scan), np.uint16)
                writer.add(scan.points, scan.pose, scan.timestamp, remission=scan.remission, semantic=semantic,
                           instance=scan.instance if semantic is not None else None)
            meta = {"generator": "mos4d-bench convert", "source": seq.provenance, "source_frames": seq.frames}
            (writer.folder / "meta.json").write_text(json.dumps(meta, indent=2, default=str) + "\n")
        os.replace(writer.folder, final)
    finally:
        shutil.rmtree(out / "sequences" / tmp_name, ignore_errors=True)
    return final


@app.command()
def convert(
    src: Path = typer.Argument(..., help="The source: a bag, a folder of clouds, a dataset root."),
    format: str = typer.Option(..., "--format", "-f", help=f"The source's format; one of: {', '.join(DATASETS)}."),
    out: Path = typer.Option(..., "--out", "-o", help="The SemanticKITTI root to write (OUT/sequences/XX)."),
    sequence: str = typer.Option(..., "--sequence", "-s", help="The id to write the sequence as, e.g. 00."),
    source_sequence: str | None = typer.Option(None, "--source-sequence",
                                               help="The sequence inside SRC (sensor, scene, bag name, folder)."),
    topic: str | None = typer.Option(None, "--topic",
                                     help="rosbag: the PointCloud2 topic (when the bag has several)."),
    poses: str = typer.Option("file", "--poses", help=POSES_HELP),
    frames: str | None = typer.Option(None, help="Frame range START:STOP of the source (stop exclusive)."),
) -> None:
    """Write SRC in the SemanticKITTI layout: scans, times, poses, labels where the source has them."""
    try:
        seq = open_sequence(src, source_sequence, format=format, frames=parse_frames(frames), poses=poses,
                            **reader_options(topic))
        final = convert_sequence(seq, out, sequence, progress=True)
    except (ValueError, ImportError, OSError) as exc:  # DatasetError is a ValueError: one line, no traceback
        fail(str(exc))
    console.print(f"wrote {len(seq)} scans of {format} {seq.name} to {final} "
                  f"(poses: {describe(seq.provenance.get('pose_source'))})", markup=False, highlight=False)
