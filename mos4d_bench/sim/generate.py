"""The public API: :func:`stream` scans in memory, :func:`simulate` writes them as SemanticKITTI."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from mos4d_bench.datasets.base import SEMANTICKITTI_POLICY
from mos4d_bench.datasets.writer import SequenceWriter
from mos4d_bench.progress import Progress
from mos4d_bench.sim.stats import RealismStats
from mos4d_bench.sim.world import WORLD_VERSION, RenderedScan, World, sequence_number
from mos4d_bench.types import Scan

GROUND_TRUTH = "ground truth"
ODOMETRY = "odometry (--pose-noise)"


def odometry_poses(poses: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Poses as a LiDAR odometry would estimate them: a drift in scale and heading plus jitter.

    The relative motion between scans is perturbed and integrated again from the first
    pose, so the error grows along the sequence as in real odometry.
    """
    scale = 1.0 + rng.normal(0.0, 0.01)
    yaw_per_m = rng.normal(0.0, 4e-4)
    out = [poses[0].copy()]
    for a, b in zip(poses[:-1], poses[1:]):
        rel = np.linalg.inv(a) @ b
        step = float(np.linalg.norm(rel[:3, 3]))
        rel[:3, 3] = rel[:3, 3] * scale + rng.normal(0.0, 0.005 + 0.002 * step, 3) * (1.0, 1.0, 0.3)
        yaw = yaw_per_m * step + rng.normal(0.0, 2e-4)
        c, s = np.cos(yaw), np.sin(yaw)
        rel[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ rel[:3, :3]
        out.append(out[-1] @ rel)
    return np.array(out)


def _world_and_poses(domain, sensor, n_scans, seed, sequence, azimuth, agent_density, pose_noise, scan_period, caster,
                     traffic):
    world = World(domain, sensor, n_scans=n_scans, seed=seed, sequence=sequence, azimuth=azimuth,
                  agent_density=agent_density, scan_period=scan_period, caster=caster, traffic=traffic)
    poses = world.poses
    if pose_noise:
        poses = odometry_poses(poses, np.random.default_rng([int(seed), sequence_number(sequence), 99]))
    return world, poses


def _to_scan(r: RenderedScan, pose: np.ndarray) -> Scan:
    return Scan(index=r.index, timestamp=r.timestamp, points=r.points, pose=pose, remission=r.remission,
                labels=SEMANTICKITTI_POLICY(r.semantic), semantic=r.semantic, instance=r.instance,
                extras={"speed": r.speed, "agent_class": r.agent_class})


def stream(domain: str = "urban", sensor: str = "hdl64", n_scans: int = 200, seed: int = 0, sequence: str = "00",
           azimuth: int | None = 2048, pose_noise: bool = False, agent_density: float = 1.0,
           scan_period: float | None = None, caster: str = "embree", traffic: str = "rich") -> Iterator[Scan]:
    """Yield the scans of one sequence in memory, exactly as :func:`simulate` would write them.

    Labels use the SemanticKITTI policy; ``extras`` hold per-point ``speed`` (float32, m/s)
    and ``agent_class`` (uint8 index into :data:`mos4d_bench.types.AGENT_CLASSES`). The pose
    is the ground truth, or the odometry estimate with ``pose_noise``.

    Example:
        >>> scans = list(stream("urban", "vlp16", n_scans=2, azimuth=64))
        >>> len(scans), sorted(scans[0].extras)
        (2, ['agent_class', 'speed'])
    """
    world, poses = _world_and_poses(domain, sensor, n_scans, seed, sequence, azimuth, agent_density, pose_noise,
                                    scan_period, caster, traffic)
    for k in range(n_scans):
        yield _to_scan(world.render(k), poses[k])


def simulate(out_root: str | Path, domain: str = "urban", sensor: str = "hdl64", sequences=("00",), n_scans: int = 200,
             seed: int = 0, azimuth: int | None = 2048, pose_noise: bool = False, agent_density: float = 1.0,
             progress: bool = True, scan_period: float | None = None, caster: str = "embree",
             traffic: str = "rich") -> Path:
    """Write ``OUT/sequences/XX/`` in the SemanticKITTI layout for each sequence id.

    Each sequence folder gets velodyne/, labels/, extras/ (per-point ``speed`` and
    ``agent_class``), calib.txt, poses.txt (camera frame, KITTI's ``Tr``), times.txt and
    meta.json (domain, sensor, seed, azimuth, scan period, agent density, traffic preset, pose source,
    package version and realism statistics). With ``pose_noise`` the poses are odometry
    estimates and poses_source.txt says so.

    Returns:
        ``out_root`` as a Path.
    """
    from mos4d_bench import __version__

    out_root = Path(out_root)
    if isinstance(sequences, str):
        sequences = [s for s in sequences.split(",") if s]
    bar = _progress(progress, len(sequences) * n_scans)
    for seq in sequences:
        seq = f"{int(seq):02d}" if str(seq).isdigit() else str(seq)
        world, poses = _world_and_poses(domain, sensor, n_scans, seed, seq, azimuth, agent_density, pose_noise,
                                        scan_period, caster, traffic)
        stats = RealismStats()
        source = ODOMETRY if pose_noise else GROUND_TRUTH
        with SequenceWriter(out_root, seq, pose_source=source if pose_noise else None) as writer:
            for k in range(n_scans):
                r = world.render(k)
                stats.add(r.semantic, r.instance, r.speed, r.agent_class)
                writer.add(r.points, poses[k], r.timestamp, remission=r.remission, semantic=r.semantic,
                           instance=r.instance, extras={"speed": r.speed, "agent_class": r.agent_class})
                bar(seq)
        meta = {
            "generator": "mos4d_bench.sim", "version": __version__, "world_version": WORLD_VERSION, "domain": domain,
            "sensor": sensor,
            "seed": int(seed), "sequence": seq, "n_scans": n_scans, "azimuth": world.sensor.azimuth,
            "beams": world.sensor.n_beams, "scan_period": world.sensor.scan_period,
            "sensor_height": world.sensor_height, "agent_density": float(agent_density), "traffic": traffic,
            "pose_source": source, "caster": caster, "rolling_shutter": False,
            "moving_speed_threshold": 0.1, "realism": stats.summary(),
        }
        (writer.folder / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    bar(None)
    return out_root


def _progress(enabled: bool, total: int):
    """A progress bar as a callable: ``bar(label)`` advances one scan, ``bar(None)`` closes it."""
    prog = Progress(total, "simulate", enabled=enabled).__enter__()

    def bar(label):
        if label is None:
            prog.__exit__(None, None, None)
        else:
            prog.describe(f"simulate sequence {label}")
            prog.advance()
    return bar
