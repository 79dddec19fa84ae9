"""KTH-RPL/DynamicMap_Benchmark's folder layout, written from any sequence and any cleaned map.

One folder per sequence, as its data scripts (``scripts/py/data/extract_semkitti.py``) and its methods
(Octomap, ERASOR, Removert, DUFOMap, ... all read ``pcd/*.pcd`` with PCL) expect::

    DIR/pcd/NNNNNN.pcd               every scan: x y z intensity (float32), points in the WORLD frame,
                                     the sensor pose in VIEWPOINT as tx ty tz qw qx qy qz
    DIR/raw_map.pcd                  all scans together (``create_rawmap``; some methods start from it)
    DIR/gt_cloud.pcd                 the labelled points, intensity 0 static / 1 dynamic
    DIR/METHOD_output.pcd            a method's cleaned map (what every DynamicMap method writes)
    DIR/eval/METHOD_output_exportGT.pcd   gt_cloud's points, intensity 1 where the cleaned map has no
                                     point within the match distance (``export_eval_pcd``'s output,
                                     which ``scripts/py/eval/evaluate_all.py`` scores)

In ``pcd/`` a labelled scan's intensity is its label (1 moving, 0 otherwise, as ``extract_semkitti.py``
writes it), an unlabelled one's the sensor's remission. ``NNNNNN`` is the frame number.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from mos4d_bench.datasets import Sequence
from mos4d_bench.maps.accumulate import Cloud, in_range, world_points
from mos4d_bench.maps.io import pose_to_viewpoint, read_pcd, viewpoint_to_pose, write_cloud, write_pcd

SCANS = "pcd"
GROUND_TRUTH = "gt_cloud.pcd"
RAW_MAP = "raw_map.pcd"


def output_name(method: str) -> str:
    """``METHOD_output.pcd`` for a method name (characters a file name should not hold become ``_``)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", method) + "_output.pcd"


def export_name(method: str) -> str:
    """``eval/METHOD_output_exportGT.pcd``, as DynamicMap's ``export_eval_pcd`` names it."""
    return "eval/" + output_name(method).removesuffix(".pcd") + "_exportGT.pcd"


def scan_intensity(labels: np.ndarray | None, remission: np.ndarray | None, n: int) -> np.ndarray:
    """A ``pcd/`` scan's intensity: 1 moving / 0 otherwise when labelled, else the remission (else 0)."""
    if labels is not None:
        return (np.asarray(labels) == 1).astype(np.float32)
    return np.zeros(n, np.float32) if remission is None else np.asarray(remission, np.float32)


def export_scans(seq: Sequence, out: str | Path, max_range: float = float("inf"),
                 on_scan: Callable[[int, int], None] | None = None) -> list[Path]:
    """Write every scan of ``seq`` as ``out/pcd/NNNNNN.pcd`` (world frame, pose in VIEWPOINT)."""
    if not seq.has_poses:
        raise ValueError(f"sequence {seq.name} has no poses: DynamicMap's scans are in the world frame, "
                         "with the pose in VIEWPOINT; give --poses kiss-icp or a poses file")
    folder = Path(out) / SCANS
    written = []
    for i, scan in enumerate(seq):
        inside = in_range(scan, max_range)
        values = scan_intensity(scan.labels, scan.remission, len(scan))[inside]
        written.append(write_pcd(folder / f"{int(scan.index):06d}.pcd", world_points(scan)[inside], values,
                                 pose_to_viewpoint(scan.pose)))
        if on_scan is not None:
            on_scan(i + 1, len(seq))
    return written


def read_scans(folder: str | Path) -> Iterator[tuple[int, np.ndarray, np.ndarray | None, np.ndarray]]:
    """(frame, world xyz, intensity, 4x4 pose) of each ``NNNNNN.pcd`` of a DynamicMap folder (or its pcd/)."""
    folder = Path(folder)
    if (folder / SCANS).is_dir():
        folder = folder / SCANS
    files = sorted((p for p in folder.glob("*.pcd") if p.stem.isdigit()), key=lambda p: int(p.stem))
    if not files:
        raise ValueError(f"{folder}: no NNNNNN.pcd scans (a DynamicMap_Benchmark folder holds them in pcd/)")
    for path in files:
        xyz, intensity, viewpoint = read_pcd(path)
        yield int(path.stem), xyz, intensity, viewpoint_to_pose(viewpoint)


def write_map_folder(out: str | Path, method: str, cleaned: Cloud, ground_truth: Cloud | None,
                     gt_removed: np.ndarray | None, ply: bool = False) -> dict[str, str]:
    """Write a cleaned map (and its ground truth and per-point evaluation) under DynamicMap's names.

    Returns {what: path relative to ``out``} of the files written (``.ply`` copies beside the maps with ``ply``).
    """
    out = Path(out)
    files = {"cleaned_map": output_name(method)}
    write_cloud(out / files["cleaned_map"], cleaned.xyz, cleaned.values, ply=ply)
    if ground_truth is not None:
        files["ground_truth_map"] = GROUND_TRUTH
        write_cloud(out / GROUND_TRUTH, ground_truth.xyz, ground_truth.values, ply=ply)
        files["evaluation"] = export_name(method)
        write_pcd(out / files["evaluation"], ground_truth.xyz, np.asarray(gt_removed, np.float32))
    if ply:
        files.update({f"{k}_ply": str(Path(v).with_suffix(".ply")) for k, v in list(files.items())
                      if k != "evaluation"})
    return files
