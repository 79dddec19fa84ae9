"""Per-step CPU latency of the baselines sceneflow, movable and lmnet at the ``hdl64`` profile.

Runs each method through the runner (which times ``step``) on an hdl64 sequence: the
synthetic ``urban`` validation sequence with ``--data default --format synthetic``, otherwise a built-in
ray-cast street (64 beams from +2 to -24.9 degrees, 2048 azimuth steps, ~120k points per
scan: ground, two facades, a parked and a passing car). lmnet needs weights (the shipped
ones by default); it is skipped with a note when they are missing.

    python benchmarks/baselines.py [--data default --format synthetic --sequence 08] [--scans 20]
                                   [--threads 1] [--method SPEC ...]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import torch
from _common import finish, parse

from mos4d_bench.baselines.lmnet.method import LMNetMethod
from mos4d_bench.datasets import open_sequence
from mos4d_bench.datasets.writer import SequenceWriter
from mos4d_bench.runner import run

# SemanticKITTI ids of the built-in street.
ROAD, BUILDING, PARKED_CAR, MOVING_CAR = 40, 50, 10, 252


def hdl64_rays(azimuth: int = 2048) -> np.ndarray:
    elevation = np.deg2rad(np.r_[np.linspace(2.0, -8.33, 32), np.linspace(-8.83, -24.9, 32)])
    yaw = np.pi - 2 * np.pi * (np.arange(azimuth) + 0.5) / azimuth
    e, a = np.meshgrid(elevation, yaw, indexing="ij")
    return np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], -1).reshape(-1, 3)


def box_hits(origin: np.ndarray, rays: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Ray distance to an axis-aligned box (slab test), inf where missed."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - origin) / rays, (hi - origin) / rays
    near = np.nanmax(np.minimum(t1, t2), axis=1)
    far = np.nanmin(np.maximum(t1, t2), axis=1)
    return np.where((far >= near) & (near > 0), near, np.inf)


def street_scan(t: float, rays: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sensor at (10 t, 0, 1.73) driving +x; returns sensor-frame points, semantics, pose."""
    origin = np.array([10.0 * t, 0.0, 1.73])
    dists = np.full((len(rays), 5), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        dists[:, 0] = np.where(rays[:, 2] < 0, -origin[2] / rays[:, 2], np.inf)  # ground z = 0
        for k, y in ((1, 9.0), (2, -9.0)):  # facades
            d = (y - origin[1]) / rays[:, 1]
            z = origin[2] + d * rays[:, 2]
            dists[:, k] = np.where((d > 0) & (z < 15.0), d, np.inf)
    parked = np.array([25.0, 4.0, 0.0]), np.array([29.5, 5.8, 1.5])
    mover_x = 40.0 - 12.0 * t  # oncoming at 12 m/s
    mover = np.array([mover_x, -4.0, 0.0]), np.array([mover_x + 4.5, -2.2, 1.5])
    dists[:, 3] = box_hits(origin, rays, *parked)
    dists[:, 4] = box_hits(origin, rays, *mover)
    which = dists.argmin(1)
    rng_m = dists[np.arange(len(rays)), which] + rng.normal(0, 0.02, len(rays))
    keep = np.isfinite(rng_m) & (rng_m < 120.0) & (rng_m > 2.5) & (rng.random(len(rays)) > 0.01)
    points = (rays[keep] * rng_m[keep, None]).astype(np.float32)
    semantic = np.array([ROAD, BUILDING, BUILDING, PARKED_CAR, MOVING_CAR], np.uint16)[which[keep]]
    pose = np.eye(4)
    pose[:3, 3] = origin
    return points, semantic, pose


def write_street(root: Path, n_scans: int) -> None:
    rays, rng = hdl64_rays(), np.random.default_rng(0)
    with SequenceWriter(root, "00") as writer:
        for i in range(n_scans):
            points, semantic, pose = street_scan(0.1 * i, rays, rng)
            writer.add(points, pose, 0.1 * i, remission=rng.uniform(0, 1, len(points)).astype(np.float32),
                       semantic=semantic)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, help="an hdl64 dataset root (default: the built-in street)")
    parser.add_argument("--format", default="semantickitti",
                        help="dataset format of --data (synthetic: --data default)")
    parser.add_argument("--sequence", default="08")
    parser.add_argument("--scans", type=int, default=20)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (lmnet)")
    parser.add_argument("--method", action="append",
                        help="a method spec (repeatable; default: sceneflow, movable, lmnet)")
    args = parse(parser, quick={"scans": 3})
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as tmp:
        if args.data is None:
            write_street(Path(tmp), args.scans)
            seq, where = open_sequence(tmp, "00"), "built-in hdl64 street"
        else:
            seq = open_sequence(args.data, args.sequence, format=args.format, frames=(0, args.scans))
            where = f"{args.data} ({args.format}) sequence {args.sequence}"
        n_points = int(np.mean([len(seq[i]) for i in range(min(3, len(seq)))]))
        print(f"{where}: {len(seq)} scans, ~{n_points} points per scan, torch threads {args.threads}")
        figures = {}
        for spec in args.method or ["sceneflow", "movable", "lmnet"]:
            if spec.startswith("lmnet") and "weights=" not in spec and not LMNetMethod.available():
                print(f"{spec:<12} skipped: no shipped weights")
                continue
            s = run(spec, seq)
            print(f"{spec:<12} latency ms mean {s['latency_ms_mean']:7.1f}  p50 {s['latency_ms_p50']:7.1f}  "
                  f"p90 {s['latency_ms_p90']:7.1f}  IoU {s['iou_final']:.3f}  peak RSS {s['peak_rss_mb']:.0f} MiB")
            figures[f"p50_ms_{spec.partition(':')[0]}"] = s["latency_ms_p50"]
    finish(**figures)


if __name__ == "__main__":
    main()
