"""Small labelled sequences for tests and method checks, written through the real writer.

A toy world: a ground plane, a wall, and a box that drives past at ``box_speed`` m/s while
the sensor moves forward. Points carry SemanticKITTI ids (40 road, 50 building,
252 moving car, 10 parked car when the box stands still, 0 unlabeled).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mos4d_bench.datasets.writer import SequenceWriter
from mos4d_bench.labels import ID

ROAD, BUILDING, CAR, MOVING_CAR, UNLABELED = ID["road"], ID["building"], ID["car"], ID["moving-car"], ID["unlabeled"]


def toy_scans(n_scans: int = 6, n_points: int = 2000, seed: int = 0, box_speed: float = 8.0,
              ego_speed: float = 5.0, scan_period: float = 0.1):
    """Yield (points (M,3) sensor frame, remission, pose, t, semantic, instance) per scan."""
    rng = np.random.default_rng(seed)
    for i in range(n_scans):
        t = i * scan_period
        pose = np.eye(4)
        pose[0, 3] = ego_speed * t
        n_ground, n_wall, n_box, n_noise = (n_points * np.array([0.6, 0.25, 0.12, 0.03])).astype(int)
        ground = np.c_[rng.uniform(-30, 30, (n_ground, 2)), np.full(n_ground, -1.73)]
        wall = np.c_[rng.uniform(-30, 30, n_wall), np.full(n_wall, 8.0), rng.uniform(-1.7, 2.0, n_wall)]
        box_x = -10.0 + box_speed * t
        box = np.c_[rng.uniform(box_x - 2, box_x + 2, n_box), rng.uniform(2.0, 4.0, n_box),
                    rng.uniform(-1.7, 0.0, n_box)]
        noise = rng.uniform(-20, 20, (n_noise, 3))
        world = np.vstack([ground, wall, box, noise])
        points = (world - pose[:3, 3]).astype(np.float32)
        semantic = np.concatenate([
            np.full(n_ground, ROAD), np.full(n_wall, BUILDING),
            np.full(n_box, MOVING_CAR if box_speed > 0 else CAR), np.full(n_noise, UNLABELED),
        ]).astype(np.uint16)
        instance = np.zeros(len(points), np.uint16)
        instance[n_ground + n_wall: n_ground + n_wall + n_box] = 1
        remission = rng.uniform(0, 1, len(points)).astype(np.float32)
        yield points, remission, pose, t, semantic, instance


def write_toy_sequence(root: str | Path, sequence: str = "00", **kwargs) -> Path:
    """Write a toy sequence in the SemanticKITTI layout; returns ``root``."""
    with SequenceWriter(root, sequence) as writer:
        for points, remission, pose, t, semantic, instance in toy_scans(**kwargs):
            writer.add(points, pose, t, remission=remission, semantic=semantic, instance=instance)
    return Path(root)
