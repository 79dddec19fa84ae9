"""Pose sources: which LiDAR->world poses a sequence's scans carry, chosen when it is opened.

``open_sequence(..., poses=SOURCE)`` with SOURCE one of:

- ``"file"``: the format's own poses (SemanticKITTI ``poses.txt`` with its calib, nuScenes ego
  poses, ...), today's behaviour;
- ``"kiss-icp"``: estimated by KISS-ICP (the ``kiss-icp`` package), once per sequence and frame
  range, cached on disk (:mod:`mos4d_bench.datasets.kiss_icp_poses`);
- ``"identity"``: none; methods that need motion compensation refuse the sequence;
- a path to a KITTI-style poses file (one 3x4 row-major pose per frame number, LiDAR frame, or
  camera frame when a ``calib.txt`` sits next to it);
- a name the reader offers (:attr:`~mos4d_bench.datasets.base.Sequence.named_pose_sources`,
  e.g. the synthetic world's ``"odometry"``).

Which poses a result used changes IoU by many points, so the choice lands in
``sequence.provenance["pose_source"]`` (and from there in every ``summary.json``); when the
reader had poses of its own and another source replaced them, the translation error of the new
poses against the reader's (ATE and RPE) is recorded beside it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mos4d_bench.datasets.base import Sequence
from mos4d_bench.datasets.kitti_io import DatasetError, camera_to_lidar_poses, read_calib, read_poses

POSE_SOURCES = ("file", "kiss-icp", "identity")


def apply_pose_source(seq: Sequence, poses: str | Path | None = "file", kiss_icp: dict[str, Any] | None = None,
                      progress: bool | None = None) -> Sequence:
    """Give ``seq`` the poses of ``poses`` (in place) and record where they came from.

    Args:
        seq: an open sequence carrying the format's own poses (or none).
        poses: ``"file"``, ``"kiss-icp"``, ``"identity"``, a reader's named source, or a poses file.
        kiss_icp: KISS-ICP configuration overrides, e.g. ``{"data": {"max_range": 50.0}}``.
        progress: show KISS-ICP's progress (default: for sequences of 50 scans or more).

    Returns:
        ``seq`` itself.
    """
    poses = "file" if poses is None else poses
    if isinstance(poses, str) and poses == "file":
        record = seq.provenance.get("pose_source")
        if isinstance(record, dict):
            record.setdefault("source", "file")
        return seq
    reference, reference_record = seq.poses, seq.provenance.get("pose_source")
    name = str(poses)
    if name == "identity":
        new, record = None, {"source": "identity", "note": "no poses: every scan at the identity"}
    elif name == "kiss-icp":
        from mos4d_bench.datasets.kiss_icp_poses import kiss_icp_poses

        new, record = kiss_icp_poses(seq, overrides=kiss_icp, progress=progress)
    elif name in seq.named_pose_sources:
        new, record = seq.named_poses(name)
    else:
        path = Path(name).expanduser()
        if not path.is_file():
            known = ", ".join([*POSE_SOURCES, *seq.named_pose_sources])
            raise DatasetError(f"{path}: no such poses file (pose sources: {known}, or a KITTI-style poses file)")
        new, record = poses_from_file(path, seq.frames)
    if new is not None and reference is not None:
        record["error_vs_reader"] = {"reference": describe(reference_record), **trajectory_error(reference, new)}
    seq.poses = new
    seq.provenance["pose_source"] = record
    return seq


def poses_from_file(path: Path, frames: list[int]) -> tuple[np.ndarray, dict[str, Any]]:
    """A KITTI-style poses file: line ``f`` is frame ``f``; camera frame when ``calib.txt`` sits beside it."""
    all_poses = read_poses(path, frames[-1] + 1)
    calib = path.parent / "calib.txt"
    if calib.is_file():
        all_poses = camera_to_lidar_poses(all_poses, read_calib(calib)["Tr"])
    record = {"source": "path", "file": str(path.resolve()),
              "frame": f"camera (inv(Tr) @ P @ Tr, Tr from {calib})" if calib.is_file() else "lidar"}
    return all_poses[frames], record


def describe(record: Any, key: bool = True) -> str:
    """One short line for a pose-source record: a log line, a memo's key, or (``key=False``, without the
    per-sequence cache key of estimated poses) a table cell."""
    if record is None:
        return "none"
    if not isinstance(record, dict):
        return str(record)
    source = record.get("source", "file")
    if source == "kiss-icp":
        return f"kiss-icp {record.get('version')}" + (f" (key {record.get('cache_key')})" if key else "")
    if source in ("file", "path"):
        kind = record.get("kind")
        where = record.get("file") or "?"
        return f"{source} {Path(where).name}" + (f" ({kind})" if kind else "")
    return str(record.get("kind") or source)


def trajectory_error(reference: np.ndarray, estimate: np.ndarray) -> dict[str, float]:
    """Translation errors of ``estimate`` against ``reference`` (both (N, 4, 4) LiDAR->world).

    ``ate_m``: KISS-ICP's absolute trajectory error (RMSE after a rigid Umeyama alignment, from
    :func:`kiss_icp.metrics.absolute_trajectory_error`; None without the package).
    ``rpe_m``: RMSE of the scan-to-scan relative translation error (evo's RPE with delta = 1
    frame; three lines of numpy, so not a dependency on evo for them).
    """
    reference, estimate = np.asarray(reference, np.float64), np.asarray(estimate, np.float64)
    rel_ref = np.linalg.inv(reference[:-1]) @ reference[1:]
    rel_est = np.linalg.inv(estimate[:-1]) @ estimate[1:]
    err = np.linalg.inv(rel_est) @ rel_ref
    rpe = float(np.sqrt(np.mean(np.sum(err[:, :3, 3] ** 2, axis=1)))) if len(err) else 0.0
    try:
        from kiss_icp.metrics import absolute_trajectory_error

        ate = float(absolute_trajectory_error(reference, estimate)[1])
    except ImportError:
        ate = None
    return {"ate_m": ate, "rpe_m": rpe, "n_poses": int(len(reference))}


def pose_columns(datasets: list[dict[str, Any]]) -> dict[str, Any]:
    """Leaderboard columns from the dataset provenance of a cell's sequences.

    ``pose_source`` (one line, each source once), and ``pose_ate_m`` / ``pose_rpe_m``: the errors against the
    reader's own poses, RMSE over all the sequences' poses (None when none was measured).
    """
    records = [(d or {}).get("pose_source") for d in datasets]
    texts = sorted({describe(r, key=False) for r in records})
    out: dict[str, Any] = {"pose_source": "; ".join(texts)}
    for key in ("ate_m", "rpe_m"):
        parts = [(r["error_vs_reader"][key], r["error_vs_reader"]["n_poses"]) for r in records
                 if isinstance(r, dict) and (r.get("error_vs_reader") or {}).get(key) is not None]
        total = sum(n for _, n in parts)
        out[f"pose_{key}"] = float(np.sqrt(sum(v * v * n for v, n in parts) / total)) if total else None
    return out
