"""Point-cloud files of maps: ``.pcd`` through pypcd4, ``.ply`` through plyfile (``pip install 'mos4d-bench[io]'``).

Maps are written as DynamicMap_Benchmark writes them: binary PCD, float32 fields ``x y z intensity``,
one row (``HEIGHT 1``), and the sensor pose, when there is one, in ``VIEWPOINT`` as
``tx ty tz qw qx qy qz`` (PCL's order, which its readers take as the sensor origin and orientation).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

IDENTITY_VIEWPOINT = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)


def pose_to_viewpoint(pose: np.ndarray) -> tuple[float, ...]:
    """A 4x4 sensor-to-world pose as ``(tx, ty, tz, qw, qx, qy, qz)``."""
    pose = np.asarray(pose, dtype=np.float64)
    qx, qy, qz, qw = Rotation.from_matrix(pose[:3, :3]).as_quat()
    return tuple(float(v) for v in (*pose[:3, 3], qw, qx, qy, qz))


def viewpoint_to_pose(viewpoint: tuple[float, ...] | list[float]) -> np.ndarray:
    """``(tx, ty, tz, qw, qx, qy, qz)`` as a 4x4 pose."""
    tx, ty, tz, qw, qx, qy, qz = (float(v) for v in viewpoint)
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_quat([qx, qy, qz, qw]).as_matrix()
    pose[:3, 3] = tx, ty, tz
    return pose


def _pypcd4():
    try:
        from pypcd4 import PointCloud
    except ImportError:
        raise ImportError("writing and reading .pcd maps needs pypcd4: pip install 'mos4d-bench[io]'") from None
    return PointCloud


def write_pcd(path: str | Path, xyz: np.ndarray, intensity: np.ndarray | None = None,
              viewpoint: tuple[float, ...] = IDENTITY_VIEWPOINT) -> Path:
    """Write ``x y z intensity`` (float32, intensity 0 when None) as a binary PCD with ``viewpoint``."""
    point_cloud = _pypcd4()
    xyz = np.asarray(xyz, dtype=np.float32).reshape(-1, 3)
    values = np.zeros(len(xyz), np.float32) if intensity is None else np.asarray(intensity, np.float32)
    cloud = point_cloud.from_points([xyz[:, 0], xyz[:, 1], xyz[:, 2], values], ("x", "y", "z", "intensity"),
                                    (np.float32,) * 4)
    cloud.metadata.viewpoint = tuple(float(v) for v in viewpoint)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    cloud.save(path)
    return path


def read_pcd(path: str | Path) -> tuple[np.ndarray, np.ndarray | None, tuple[float, ...]]:
    """(xyz float32 (N, 3), intensity (N,) or None, viewpoint) of a PCD file."""
    point_cloud = _pypcd4()
    try:
        cloud = point_cloud.from_path(Path(path))
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"{path}: not a readable PCD file ({exc})") from None
    data = cloud.numpy()
    fields = list(cloud.fields)
    xyz = np.stack([data[:, fields.index(f)] for f in "xyz"], axis=1).astype(np.float32)
    intensity = data[:, fields.index("intensity")].astype(np.float32) if "intensity" in fields else None
    return xyz, intensity, tuple(float(v) for v in cloud.metadata.viewpoint)


def write_ply(path: str | Path, xyz: np.ndarray, intensity: np.ndarray | None = None) -> Path:
    """Write a binary little-endian PLY of vertices ``x y z intensity`` (float32)."""
    try:
        from plyfile import PlyData, PlyElement
    except ImportError:
        raise ImportError("writing .ply maps needs plyfile: pip install 'mos4d-bench[io]'") from None
    xyz = np.asarray(xyz, dtype=np.float32).reshape(-1, 3)
    vertex = np.zeros(len(xyz), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("intensity", "f4")])
    vertex["x"], vertex["y"], vertex["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    vertex["intensity"] = 0.0 if intensity is None else intensity
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    PlyData([PlyElement.describe(vertex, "vertex")]).write(str(path))
    return path


def write_cloud(path: str | Path, xyz: np.ndarray, intensity: np.ndarray | None = None, ply: bool = False,
                viewpoint: tuple[float, ...] = IDENTITY_VIEWPOINT) -> list[Path]:
    """``path`` (a ``.pcd``) and, with ``ply``, the same points beside it as ``.ply``."""
    written = [write_pcd(path, xyz, intensity, viewpoint)]
    if ply:
        written.append(write_ply(Path(path).with_suffix(".ply"), xyz, intensity))
    return written
