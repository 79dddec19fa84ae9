"""Training samples for MapMOS: a sequential replay that builds, per scan, the scan and the local map
as the method sees them, with labels for both (MapMOS' ``MapMOSDataset.get_scan_and_map``), cached on
disk; and MapMOS' augmentation (``TrainingModule.augmentation``).

The map's labels come from a second voxel map of ground truth (``gt_map``, the local map's voxels and
extent): every labelled scan point adds +1 (moving) or -1 (static) to its voxel as a mean per scan, and
a map point is moving when its voxel's sum is positive, read before the current scan is added. As in
MapMOS, points without a label (-1) are dropped before anything else; samples are in the current
scan's sensor frame. Unlike MapMOS' cache, a sample keeps only the points within ``max_range`` of the
sensor (what the method feeds the network), which bounds the cache.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from mos4d_bench.methods.mapmos.voxelmap import BeliefMap, LocalMap, kiss_preprocess
from mos4d_bench.progress import track

MAP_KEYS = ("map_voxel_size", "map_points_per_voxel", "map_min_range", "map_max_range")


def cache_key(seq: Any, p: dict[str, Any], stride: int) -> str:
    """What a sequence's cached samples depend on: the data, its poses, the map rules, range and stride."""
    prov = seq.provenance
    source = prov.get("pose_source")
    facts = {"data": [prov.get("format"), prov.get("root"), prov.get("sequence"), prov.get("frames")],
             "poses": source if isinstance(source, dict) else None, "stride": int(stride),
             "map": [float(p[k]) for k in MAP_KEYS], "max_range": float(p["max_range"]), "version": 1}
    return hashlib.sha1(json.dumps(facts, sort_keys=True, default=str).encode()).hexdigest()[:12]


def replay(seq: Any, p: dict[str, Any], stride: int = 1):
    """Yield ``(position, sample)`` for every ``stride``-th scan of ``seq``, replayed from its start.

    A sample holds ``scan`` (S, 3) float32 and ``scan_labels`` (S,) int8, ``map`` (K, 3) float32,
    ``map_age`` (K,) int32 (scans since the point's scan) and ``map_labels`` (K,) int8.
    """
    local = LocalMap(p["map_voxel_size"], p["map_max_range"], int(p["map_points_per_voxel"]))
    truth = BeliefMap(p["map_voxel_size"], p["map_max_range"])
    anchor = None
    for i in range(len(seq)):
        scan = seq[i]
        if scan.labels is None:
            raise ValueError(f"mapmos training needs labels; sequence {seq.name} scan {scan.index} has none")
        valid = scan.labels != -1
        points = np.asarray(scan.points, np.float64)[valid]
        labels = scan.labels[valid].astype(np.int8)
        pose = np.asarray(scan.pose, np.float64)
        anchor = np.linalg.inv(pose) if anchor is None else anchor
        pose = anchor @ pose
        location = pose[:3, 3]
        map_points, map_ts = local.points, local.timestamps
        map_labels = (truth.get(map_points) > 0).astype(np.int8)
        sensor = kiss_preprocess(points, p["map_min_range"], p["map_max_range"], p["map_voxel_size"])
        local.update(sensor @ pose[:3, :3].T + location, location, i)
        truth.update(points @ pose[:3, :3].T + location, np.where(labels == 1, 1.0, -1.0))
        truth.remove_far(location)
        if i % stride:
            continue
        rot = pose[:3, :3]
        map_sensor = (map_points - location) @ rot  # into the scan's frame: R^T (p - t)
        keep_scan = np.linalg.norm(points, axis=1) <= p["max_range"]
        keep_map = np.linalg.norm(map_sensor, axis=1) <= p["max_range"]
        yield i, {"scan": points[keep_scan].astype(np.float32), "scan_labels": labels[keep_scan],
                  "map": map_sensor[keep_map].astype(np.float32), "map_age": (i - map_ts[keep_map]).astype(np.int32),
                  "map_labels": map_labels[keep_map]}


def cache_sequence(seq: Any, p: dict[str, Any], folder: Path, stride: int = 1) -> list[Path]:
    """The sample files of ``seq`` (written once; ``COMPLETE`` marks a finished cache)."""
    folder = Path(folder)
    done = folder / "COMPLETE"
    if done.is_file():
        return [folder / name for name in json.loads(done.read_text())["files"]]
    folder.mkdir(parents=True, exist_ok=True)
    files = []
    for i, sample in track(replay(seq, p, stride), total=math.ceil(len(seq) / stride),
                           description=f"mapmos samples of sequence {seq.name}"):
        path = folder / f"{i:06d}.npz"
        tmp = folder / f"{i:06d}.tmp.npz"
        np.savez(tmp, **sample)
        tmp.replace(path)
        files.append(path)
    done.write_text(json.dumps({"files": [f.name for f in files], "sequence": seq.name, "n_scans": len(seq)}))
    return files


def load_sample(path: Path) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def moving_fraction(sample: dict[str, np.ndarray]) -> float:
    labels = sample["scan_labels"]
    return float((labels == 1).mean()) if len(labels) else 0.0


def to_points(sample: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(P, 4)`` float32 ``[x, y, z, t]`` (scan t = 0 first, map t = -1), ``(P,)`` float32 scan indices
    (the scan 0, map points ``-age``) and ``(P,)`` float32 labels."""
    scan, cloud = sample["scan"], sample["map"]
    xyzt = np.zeros((len(scan) + len(cloud), 4), np.float32)
    xyzt[:len(scan), :3], xyzt[len(scan):, :3], xyzt[len(scan):, 3] = scan, cloud, -1.0
    indices = np.concatenate([np.zeros(len(scan), np.float32), -sample["map_age"].astype(np.float32)])
    labels = np.concatenate([sample["scan_labels"], sample["map_labels"]]).astype(np.float32)
    return xyzt, indices, labels


def _rotation(angles: np.ndarray) -> np.ndarray:
    cx, cy, cz = np.cos(angles)
    sx, sy, sz = np.sin(angles)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def augment(xyzt: np.ndarray, indices: np.ndarray, labels: np.ndarray, rng: np.random.Generator
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """MapMOS' augmentation of one sample: a box crop around a random scan point (half-widths drawn
    from N(15, 2) m in x and y), a rotation about z, a small rotation perturbation (0.2 rad sigma,
    clipped at 0.5), random flips of x and y, a random scale per axis in [0.8, 1.2], and a random
    dropout of up to half the points."""
    scan_rows = np.flatnonzero(xyzt[:, 3] == 0)
    centre = xyzt[rng.choice(scan_rows), :3] if len(scan_rows) else np.zeros(3, np.float32)
    half = rng.normal(15, 2, size=2)
    d = np.abs(xyzt[:, :2] - centre[:2])
    keep = (d[:, 0] < half[0]) & (d[:, 1] < half[1])
    xyzt, indices, labels = xyzt[keep].copy(), indices[keep], labels[keep]
    yaw = rng.uniform(0, 2 * np.pi)
    rot = _rotation(np.array([0.0, 0.0, yaw])) @ _rotation(np.clip(0.2 * rng.normal(size=3), -0.5, 0.5))
    flip = np.where(rng.random(2) > 0.5, -1.0, 1.0)
    scale = rng.uniform(0.8, 1.2, size=3)
    xyz = xyzt[:, :3].astype(np.float64) @ rot * np.r_[flip, 1.0] * scale
    xyzt[:, :3] = xyz.astype(np.float32)
    keep = rng.random(len(xyzt)) < rng.uniform(0.5, 1.0)
    return xyzt[keep], indices[keep], labels[keep]
