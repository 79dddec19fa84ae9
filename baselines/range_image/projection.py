"""Spherical projection of a LiDAR scan to a range image (RangeNet++ / LMNet convention).

Rows run from the top of the vertical field of view (``fov_up``) down to ``fov_down``;
columns run with azimuth from the rear (-x) through the front (+x, the middle column).
When several points fall into one pixel the nearest one is kept, as in RangeNet++: it is
the one a sensor with that pixel's ray would have seen.

Two conventions (``RangeProjection.convention``):

- ``lmnet``: operation for operation as the LiDAR-MOS release (``common/laserscan.py`` of its
  dataloader, ``utils/utils.py:range_projection`` of its residual images): the field of view
  is ``|fov_up| + |fov_down|`` in radians as ``deg / 180 * pi``; a scan is projected in
  float64 (the dataloader's points come out of a float64 homogeneous transform), points
  written far to near in ``np.argsort(depth)[::-1]`` order, and the network's input mask is
  ``index > 0`` (so the pixel holding point 0 is fed as empty, as the release does); range
  images for residuals are float32 and hold only points inside ``(min_range, max_range)``.
- ``v1``: this project's first version, which the shipped ``lmnet_urban.pt`` was trained on:
  float32 angles, a stable far-to-near order, every filled pixel fed, and residual range
  images holding every point (a point nearer than ``min_range`` hides the ones behind it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Range-image size and vertical field of view (degrees) per sensor profile.
SENSOR_PROFILES: dict[str, dict[str, float]] = {
    "hdl64": {"H": 64, "W": 2048, "fov_up": 3.0, "fov_down": -25.0},
    "hdl32": {"H": 32, "W": 1024, "fov_up": 10.67, "fov_down": -30.67},
    "vlp16": {"H": 16, "W": 1024, "fov_up": 15.0, "fov_down": -15.0},
    "os128": {"H": 128, "W": 1024, "fov_up": 22.5, "fov_down": -22.5},
}
DEFAULT_PROFILE = "hdl64"
CONVENTIONS = ("lmnet", "v1")


def lmnet_pixels(xyz: np.ndarray, H: int, W: int, fov_up: float, fov_down: float
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel row, column and range of each point, computed as LiDAR-MOS does (in ``xyz``'s dtype)."""
    up, down = fov_up / 180.0 * np.pi, fov_down / 180.0 * np.pi
    fov = abs(down) + abs(up)
    depth = np.linalg.norm(xyz, 2, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):  # a point at the origin has no direction
        yaw = -np.arctan2(xyz[:, 1], xyz[:, 0])
        pitch = np.arcsin(xyz[:, 2] / depth)
    proj_x = 0.5 * (yaw / np.pi + 1.0)
    proj_y = 1.0 - (pitch + abs(down)) / fov
    proj_x *= W
    proj_y *= H
    px = np.nan_to_num(np.maximum(0, np.minimum(W - 1, np.floor(proj_x)))).astype(np.int64)
    py = np.nan_to_num(np.maximum(0, np.minimum(H - 1, np.floor(proj_y)))).astype(np.int64)
    return py, px, depth


@dataclass(frozen=True)
class RangeProjection:
    """A range-image geometry: ``H`` rows by ``W`` columns over ``[fov_down, fov_up]`` degrees.

    Example:
        >>> import numpy as np
        >>> proj = RangeProjection(H=4, W=8, fov_up=10.0, fov_down=-10.0)
        >>> image = proj.project(np.array([[10.0, 0.0, 0.0], [0.0, 5.0, 0.0]], np.float32))
        >>> image.range[image.py, image.px].tolist()
        [10.0, 5.0]
    """

    H: int = 64
    W: int = 2048
    fov_up: float = 3.0
    fov_down: float = -25.0
    convention: str = "v1"

    def __post_init__(self) -> None:
        if self.convention not in CONVENTIONS:
            raise ValueError(f"projection convention must be one of {CONVENTIONS}, got {self.convention!r}")

    @classmethod
    def for_sensor(cls, sensor: str | None, meta: dict | None = None, convention: str = "v1",
                   **overrides: float | None) -> RangeProjection:
        """The geometry of a sensor profile (hdl64 when unknown), with explicit values winning.

        A simulator's ``meta.json`` (``beams``, ``azimuth``) sets H and W when present, so that
        one pixel stays one firing when a sequence was rendered at another azimuth resolution.
        """
        base = dict(SENSOR_PROFILES.get(sensor or DEFAULT_PROFILE, SENSOR_PROFILES[DEFAULT_PROFILE]))
        meta = meta or {}
        for key, field_ in (("H", "beams"), ("W", "azimuth")):
            if isinstance(meta.get(field_), int) and meta[field_] > 0:
                base[key] = meta[field_]
        base.update({k: v for k, v in overrides.items() if v is not None})
        return cls(H=int(base["H"]), W=int(base["W"]), fov_up=float(base["fov_up"]), fov_down=float(base["fov_down"]),
                   convention=convention)

    def pixels(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel row, column and range of each point; points outside the field of view are clamped."""
        xyz = np.asarray(points, dtype=np.float32)[:, :3]
        if self.convention == "lmnet":
            return lmnet_pixels(xyz, self.H, self.W, self.fov_up, self.fov_down)
        depth = np.linalg.norm(xyz, axis=1)
        safe = np.maximum(depth, 1e-6)
        yaw = -np.arctan2(xyz[:, 1], xyz[:, 0])
        pitch = np.arcsin(np.clip(xyz[:, 2] / safe, -1.0, 1.0))
        up, down = np.radians(self.fov_up), np.radians(self.fov_down)
        u = 0.5 * (yaw / np.pi + 1.0) * self.W
        v = (1.0 - (pitch - down) / (up - down)) * self.H
        px = np.clip(np.floor(u), 0, self.W - 1).astype(np.int64)
        py = np.clip(np.floor(v), 0, self.H - 1).astype(np.int64)
        return py, px, depth

    def range_image(self, points: np.ndarray, min_range: float = 0.0, max_range: float = np.inf) -> np.ndarray:
        """(H, W) float32 range of the nearest point per pixel, -1 where no point fell.

        With the ``lmnet`` convention only points inside ``(min_range, max_range)`` are projected.
        """
        if self.convention == "lmnet":
            xyz = np.asarray(points, dtype=np.float32)[:, :3]
            depth = np.linalg.norm(xyz, 2, axis=1)
            points = xyz[(depth > min_range) & (depth < max_range)]
        py, px, depth = self.pixels(points)
        image = np.full((self.H, self.W), np.inf, dtype=np.float32)
        # minimum.at keeps the nearest point without sorting.
        np.minimum.at(image, (py, px), depth.astype(np.float32))
        image[np.isinf(image)] = -1.0
        return image

    def project(self, points4: np.ndarray) -> ProjectedScan:
        """Project (M, 3 or 4) points; the nearest point of each pixel fills that pixel."""
        points4 = np.asarray(points4, dtype=np.float32)
        if self.convention == "lmnet":
            py, px, depth = lmnet_pixels(points4[:, :3].astype(np.float64), self.H, self.W, self.fov_up, self.fov_down)
            order = np.argsort(depth)[::-1]
        else:
            py, px, depth = self.pixels(points4)
            # Write far to near so that the nearest point of a pixel is written last and wins.
            order = np.argsort(-depth, kind="stable")
        flat = py[order] * self.W + px[order]
        index = np.full(self.H * self.W, -1, dtype=np.int64)
        index[flat] = order
        index = index.reshape(self.H, self.W)
        valid = index >= 0
        mask = index > 0 if self.convention == "lmnet" else valid
        rng = np.full((self.H, self.W), -1.0, dtype=np.float32)
        xyz = np.zeros((self.H, self.W, 3), dtype=np.float32)
        remission = np.zeros((self.H, self.W), dtype=np.float32)
        rng[valid] = depth[index[valid]]
        xyz[valid] = points4[index[valid], :3]
        if points4.shape[1] > 3:
            remission[valid] = points4[index[valid], 3]
        return ProjectedScan(rng, xyz, remission, index, py, px, depth.astype(np.float32), mask)


@dataclass
class ProjectedScan:
    """A scan as a range image plus the pixel of each of its points.

    Attributes:
        range: (H, W) range of the kept point, -1 for empty pixels.
        xyz: (H, W, 3) coordinates of the kept point, 0 for empty pixels.
        remission: (H, W).
        index: (H, W) index of the kept point in the scan, -1 for empty pixels.
        py, px: (M,) pixel row and column of every point.
        depth: (M,) range of every point.
        mask: (H, W) pixels fed to the network (the filled ones; ``lmnet``: but the one of point 0).
    """

    range: np.ndarray
    xyz: np.ndarray
    remission: np.ndarray
    index: np.ndarray
    py: np.ndarray
    px: np.ndarray
    depth: np.ndarray
    mask: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.mask is None:
            self.mask = self.index >= 0

    @property
    def valid(self) -> np.ndarray:
        return self.index >= 0
