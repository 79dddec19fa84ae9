"""Spinning LiDAR sensor profiles and the measurement model (noise, dropout, remission, laser offsets and gains).

A profile fixes the beam elevations, the azimuth steps per revolution, range limits and
noise. The mount height belongs to the vehicle, so the domain sets it.

Example:
    >>> profile = sensor_profile("hdl64", azimuth=256)
    >>> profile.ray_directions().shape
    (16384, 3)
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class SensorProfile:
    """A rotating multi-beam LiDAR.

    Attributes:
        name: profile name (``hdl64``, ``hdl32``, ``vlp16``, ``os128``).
        elevations_deg: beam elevations, top beam first.
        azimuth: firing steps per revolution.
        max_range: returns beyond this (m) are lost.
        min_range: returns nearer than this (m) are dropped; stands in for the ego body,
            which hides the ground around the car in every real recording.
        range_noise: standard deviation of the range error (m) of a strong, near return.
        dropout: probability that any return is lost (besides weak far returns).
        scan_period: one revolution (s); 0.1 at 10 Hz.
        beam_offset_z: per beam, the laser's height above the sensor origin (m); a
            Velodyne's lasers sit in blocks above its base, so near points appear at
            higher elevations than their beam's.
        beam_gain: per beam, the intensity gain of its laser-detector pair (rings of
            brighter and darker remission in real scans).
        divergence: beam divergence (rad): grazing hits spread over a footprint, whose
            depth adds range noise.
        mount_height: the sensor's height above the road (m) where a dataset fixes it with the
            sensor (nuScenes' roof mount); None: the domain's vehicle decides.
    """

    name: str
    elevations_deg: tuple[float, ...]
    azimuth: int = 2048
    max_range: float = 120.0
    min_range: float = 2.5
    range_noise: float = 0.02
    dropout: float = 0.01
    scan_period: float = 0.1
    beam_offset_z: tuple[float, ...] | None = None
    beam_gain: tuple[float, ...] | None = None
    divergence: float = 0.002
    mount_height: float | None = None

    @property
    def n_beams(self) -> int:
        return len(self.elevations_deg)

    def ray_directions(self) -> np.ndarray:
        """Unit ray directions (beams x azimuth, 3) in the sensor frame, beam-major.

        Azimuth runs clockwise from the rear like a Velodyne's firing order, so that a
        range image of the points reads left to right.
        """
        elevation = np.deg2rad(np.asarray(self.elevations_deg, dtype=np.float64))
        azimuth = np.pi - 2.0 * np.pi * (np.arange(self.azimuth) + 0.5) / self.azimuth
        e, a = np.meshgrid(elevation, azimuth, indexing="ij")
        d = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=-1)
        return d.reshape(-1, 3)

    def ray_offsets_z(self) -> np.ndarray:
        """(beams x azimuth,) height of each ray's laser above the sensor origin (m)."""
        offsets = np.zeros(self.n_beams) if self.beam_offset_z is None else np.asarray(self.beam_offset_z)
        return np.repeat(offsets, self.azimuth).astype(np.float32)

    def ray_gains(self) -> np.ndarray:
        """(beams x azimuth,) intensity gain of each ray's laser."""
        gains = np.ones(self.n_beams) if self.beam_gain is None else np.asarray(self.beam_gain)
        return np.repeat(gains, self.azimuth).astype(np.float32)

    def measure(self, ranges: np.ndarray, reflectivity: np.ndarray, cos_incidence: np.ndarray,
                gain: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Turn true hit distances into measured ranges and remissions.

        Remission: the material's reflectivity times the laser's gain, falling with grazing
        incidence and a little with range, with speckle. Range noise grows with range and
        for weak returns (a lower signal-to-noise ratio) and with the footprint depth of
        grazing hits; weak far returns drop out first (dark paint at 80 m is often missing
        in real scans while bright signs survive).

        Args:
            ranges: (N,) true distances of the hits.
            reflectivity: (N,) material reflectivity in [0, 1].
            cos_incidence: (N,) |cos| of the angle between ray and surface normal.
            gain: (N,) the gains of the rays' lasers.
            rng: the scan's generator.

        Returns:
            (keep mask, measured range, measured remission), each (N,).
        """
        n = len(ranges)
        f32 = np.float32
        r, rho, cos = ranges.astype(f32), reflectivity.astype(f32), cos_incidence.astype(f32)
        speckle, draw = rng.random((2, n), dtype=f32)  # uniform speckle is plenty; normal draws cost 5x
        intensity = rho * (f32(0.6) + f32(0.4) * cos) * gain * (f32(1.0) - f32(0.2 / self.max_range) * r)
        intensity = np.clip(intensity * (f32(0.86) + f32(0.28) * speckle), 0.0, 1.0)
        # Received power ~ reflectivity * cos / r^2: the return weakens with range and darkness.
        cos = np.maximum(cos, f32(0.05))
        snr = (rho * cos + f32(0.01)) / np.maximum(r * f32(1 / 30.0), f32(0.2)) ** 2
        weak = f32(0.004) / snr - f32(0.05)
        # Glass and black paint reflect the beam away: their returns are often missing, even near.
        specular = (f32(0.06) - rho) * f32(15.0)
        lost = draw < np.maximum(np.maximum(weak, np.minimum(specular, f32(0.75))), f32(self.dropout))
        # A grazing hit spreads over a footprint whose depth adds range noise.
        footprint = f32(0.5 * self.divergence) * r * np.minimum(np.sqrt(np.maximum(f32(1.0) - cos * cos, 0.0)) / cos,
                                                              f32(20.0))
        sigma = np.sqrt((f32(self.range_noise) * (f32(1.0) + f32(0.25) / np.sqrt(snr))) ** 2 + footprint * footprint)
        measured = r + rng.standard_normal(n, dtype=f32) * sigma
        keep = ~lost & (measured > self.min_range) & (measured < self.max_range)
        return keep, measured, intensity.astype(np.float32)


def _hdl64() -> SensorProfile:
    """KITTI's Velodyne HDL-64E: two blocks of 32 lasers (upper +2 to -8.33 deg every 1/3 deg,
    lower -8.83 to -24.33 deg every 1/2 deg) and a gain per laser.

    A factory calibration puts the upper block's lasers 0.19-0.21 m and the lower block's
    0.105-0.125 m above the sensor's base; where KITTI's frame origin sits is not published.
    Taking it at the lower block leaves the upper lasers about 0.085 m above it, which is what
    brings near points of the top beams to the +4.5 deg seen in real scans.
    """
    upper = np.linspace(2.0, -8.33, 32)
    lower = np.linspace(-8.83, -24.33, 32)
    elevations = tuple(float(round(v, 4)) for v in np.concatenate([upper, lower]))
    unit = np.random.default_rng(64)  # one physical sensor: the same lasers in every world
    offsets = np.concatenate([unit.uniform(0.19, 0.21, 32), unit.uniform(0.105, 0.125, 32)]) - 0.115
    gains = np.exp(unit.normal(0.0, 0.12, 64))
    return SensorProfile("hdl64", elevations, azimuth=2048, max_range=120.0,
                         beam_offset_z=tuple(float(round(v, 4)) for v in offsets),
                         beam_gain=tuple(float(round(v, 4)) for v in gains))


def _hdl32() -> SensorProfile:
    """nuScenes' Velodyne HDL-32E (LIDAR_TOP): 32 lasers every 4/3 deg from +10.67 to -30.67 deg, spinning
    at 20 Hz (0.05 s) with ~1080 firings per turn, returns to ~100 m (the sample's farthest are ~105 m),
    2 cm accuracy, a gain per laser; on nuScenes' roof mount, 1.84 m above the road (its calibrated
    sensor height over the ego frame's ground plane).
    """
    elevations = tuple(float(round(v, 4)) for v in np.linspace(10.67, -30.67, 32))
    gains = np.exp(np.random.default_rng(32).normal(0.0, 0.12, 32))  # one physical unit, as hdl64's
    return SensorProfile("hdl32", elevations, azimuth=1080, max_range=100.0, range_noise=0.02, scan_period=0.05,
                         beam_gain=tuple(float(round(v, 4)) for v in gains), mount_height=1.84)


PROFILES: dict[str, SensorProfile] = {
    "hdl64": _hdl64(),
    "hdl32": _hdl32(),
    # VLP-16: 16 beams every 2 deg over +-15 deg, 100 m; the sparse case.
    "vlp16": SensorProfile("vlp16", tuple(float(v) for v in np.linspace(15.0, -15.0, 16)),
                           azimuth=1800, max_range=100.0, range_noise=0.03),
    # Ouster OS1-128: 128 beams evenly over +-22.5 deg.
    "os128": SensorProfile("os128", tuple(float(v) for v in np.linspace(22.5, -22.5, 128)),
                           azimuth=1024, max_range=120.0, range_noise=0.015),
}


def sensor_profile(name: str, azimuth: int | None = None, scan_period: float | None = None) -> SensorProfile:
    """A named profile, optionally with another azimuth resolution or scan period."""
    try:
        profile = PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown sensor profile {name!r}; known: {', '.join(PROFILES)}") from None
    if azimuth is not None:
        if azimuth < 8:
            raise ValueError(f"azimuth must be at least 8 steps, got {azimuth}")
        profile = replace(profile, azimuth=int(azimuth))
    if scan_period is not None:
        profile = replace(profile, scan_period=float(scan_period))
    return profile
