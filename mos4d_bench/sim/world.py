"""One sequence of the synthetic world: layout, traffic and the LiDAR scans it produces.

The whole scan is taken at the scan's timestamp (no rolling shutter): like a
motion-compensated scan, every ray sees the world frozen at that instant.
"""

from __future__ import annotations

import itertools
import zlib
from dataclasses import dataclass

import numpy as np

from mos4d_bench.sim.agents import Agent
from mos4d_bench.sim.classes import VEGETATION
from mos4d_bench.sim.domains import get_domain, get_traffic
from mos4d_bench.sim.ego import body_mask, plan_ego
from mos4d_bench.sim.raycast import CASTERS, AgentCaster
from mos4d_bench.sim.route import Corridor, StreetGrid
from mos4d_bench.sim.scene import build_scene
from mos4d_bench.sim.sensor import sensor_profile
from mos4d_bench.sim.shapes import PAINT
from mos4d_bench.sim.streets import ROAD, parking_slots, road_surface
from mos4d_bench.sim.terrain import Ground
from mos4d_bench.sim.traffic import Traffic

# Bump when the generator's output changes: cached datasets are keyed by it.
# 4: calibrated against SemanticKITTI (issue 19): crowned, sloping roads, curbs, driveways, verges, facades with
#    depth, hedges, KITTI's HDL-64E layout with laser offsets and gains, remission by material, traffic presets.
WORLD_VERSION = 4
OUTLIER = 1  # SemanticKITTI "outlier": spurious returns, ignored by the MOS evaluation
OUTLIER_RATE = 5e-4


@dataclass
class RenderedScan:
    """A scan as the sensor saw it, before any file format.

    Attributes:
        points: float32 (M, 3) in the sensor frame; remission float32 (M,).
        semantic, instance: uint16 (M,); speed float32 (M,) m/s; agent_class uint8 (M,).
        pose: float64 (4, 4) ground-truth LiDAR-to-world; timestamp: s.
    """

    index: int
    timestamp: float
    points: np.ndarray
    remission: np.ndarray
    semantic: np.ndarray
    instance: np.ndarray
    speed: np.ndarray
    agent_class: np.ndarray
    pose: np.ndarray


def rotate(columns: list[np.ndarray], rot: np.ndarray) -> np.ndarray:
    """(N, 3) float32 ``rot @ v`` for vectors given as three coordinate columns.

    Plain elementwise numpy on purpose: a (N, 3) @ (3, 3) matmul goes to a multithreaded
    BLAS whose spinning threads cost several times the work on a shared 2-core machine.
    """
    out = np.empty((len(columns[0]), 3), np.float32)
    r = rot.astype(np.float32)
    for j in range(3):
        acc = columns[0] * r[j, 0]
        acc += columns[1] * r[j, 1]
        acc += columns[2] * r[j, 2]
        out[:, j] = acc
    return out


def sequence_number(sequence: str | int) -> int:
    """A stable integer for a sequence id ("08" -> 8, other names by CRC32)."""
    text = str(sequence)
    return int(text) if text.isdigit() else zlib.crc32(text.encode())


class World:
    """The world of one sequence. Building it lays out streets, scene and traffic; scans are cast on demand.

    Args:
        domain: ``urban`` or ``park``.
        sensor: ``hdl64``, ``vlp16`` or ``os128``.
        n_scans: scans in the sequence.
        seed: the seed; with the other arguments it fixes every byte of the output.
        sequence: sequence id, mixed into the seed so that sequences differ.
        azimuth: azimuth steps per revolution (None: the profile's).
        agent_density: multiplies the number of moving agents (1.0: the domain's default).
        scan_period: seconds per scan (None: the profile's, 0.1).
        caster: ``embree`` or ``warp``.
        traffic: ``rich`` (the domain's traffic: a strong training signal) or ``kitti-like``
            (SemanticKITTI's share of moving points; the ego drives most of the time).

    Example:
        >>> w = World("urban", "vlp16", n_scans=2, seed=0, azimuth=64)
        >>> scan = w.render(1)
        >>> scan.points.shape[1], scan.semantic.dtype.name
        (3, 'uint16')
    """

    def __init__(self, domain: str = "urban", sensor: str = "hdl64", n_scans: int = 200, seed: int = 0,
                 sequence: str | int = "00", azimuth: int | None = None, agent_density: float = 1.0,
                 scan_period: float | None = None, caster: str = "embree", traffic: str = "rich") -> None:
        if n_scans < 1:
            raise ValueError(f"n_scans must be at least 1, got {n_scans}")
        if agent_density < 0:
            raise ValueError(f"agent_density must be >= 0, got {agent_density}")
        self.domain = get_domain(domain)
        self.traffic = get_traffic(traffic)
        self.sensor = sensor_profile(sensor, azimuth, scan_period)
        self.n_scans = n_scans
        key = [int(seed), sequence_number(sequence), zlib.crc32(domain.encode())]
        # Independent streams: more agents do not move a single building.
        layout_rng, scene_rng, traffic_rng = (np.random.default_rng(key + [part]) for part in (1, 2, 3))
        self._noise_key = key + [4]
        period = self.sensor.scan_period
        self.times = np.arange(n_scans) * period
        duration = float(self.times[-1])
        self.grid = StreetGrid.random(self.domain, duration * self.domain.ego_speed[1] * 1.1 + 400.0, layout_rng)
        self.ground = Ground(self.grid, self.domain, layout_rng)
        self.ego = plan_ego(self.domain, self.grid, duration, layout_rng, self.traffic)
        ego_xy = self.ego.path.position(self.ego.s_at(np.arange(0.0, duration + 0.25, 0.25)))
        self.corridor = Corridor(ego_xy, self.sensor.max_range + 20.0)
        counter = itertools.count(1)
        next_instance = lambda: next(counter)  # noqa: E731
        parked = parking_slots(self.grid, self.domain, self.corridor, self.ground, scene_rng, next_instance)
        traffic = Traffic(self.domain, self.grid, self.corridor, self.ego, self.times, traffic_rng, agent_density,
                          next_instance, self.traffic)
        parked = traffic.populate(parked)
        self.agents: list[Agent] = traffic.run()
        self._agent_z = []
        for a in self.agents:
            a.track()
            self._agent_z.append(self.ground.height(a.xy))
        self.scene = build_scene(self.domain, self.grid, self.ground, self.corridor, parked, scene_rng, next_instance)
        self.sensor_height = self.sensor.mount_height or self.domain.sensor_height
        self.poses = self.ego.poses(self.times, self.sensor_height, self.ground,
                                    np.deg2rad(self.domain.mount_pitch_deg))
        self._static = CASTERS[caster](self.scene.vertices, self.scene.faces)
        self._agent_caster = AgentCaster(CASTERS[caster], self.sensor.elevations_deg, self.sensor.azimuth,
                                         self.sensor.max_range)
        self._dirs = self.sensor.ray_directions().astype(np.float32)
        self._dir_cols = [np.ascontiguousarray(self._dirs[:, i]) for i in range(3)]
        self._dz = self.sensor.ray_offsets_z()
        self._gain = self.sensor.ray_gains()
        self._free = ~body_mask(self._dirs, self._dz, self.sensor_height)
        self._agent_xy = np.stack([a.xy for a in self.agents], 1) if self.agents else np.zeros((n_scans, 0, 2))
        self._radius = np.array([a.radius() for a in self.agents])

    def __len__(self) -> int:
        return self.n_scans

    def _agents_at(self, k: int, origin: np.ndarray) -> list[tuple]:
        """(id, pose key, position, yaw, radius, mesh factory) of the agents within range at scan k."""
        dist = np.linalg.norm(self._agent_xy[k] - origin[:2], axis=1)
        out = []
        for i in np.flatnonzero(dist < self.sensor.max_range + self._radius + 1.0):
            a = self.agents[i]
            key = a.pose_key(k)
            out.append((int(i), key, np.array([a.xy[k, 0], a.xy[k, 1], self._agent_z[i][k]]), float(a.yaw[k]),
                        self._radius[i],
                        lambda a=a, key=key: a.local_mesh(key)))
        return out

    def rays(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(origins, directions), each (N, 3) float32 in the world, of scan ``k``'s rays."""
        rot, origin = self.poses[k][:3, :3], self.poses[k][:3, 3]
        dirs_w = rotate(self._dir_cols, rot)
        # Each laser fires from its own height above the sensor origin (the HDL-64E's two blocks).
        up = rot[:, 2].astype(np.float32)
        origins = np.empty_like(dirs_w)
        for j in range(3):
            origins[:, j] = self._dz * up[j] + np.float32(origin[j])
        return origins, dirs_w

    def render(self, k: int) -> RenderedScan:
        """Cast scan ``k``: every ray against the scene and the agents, then the sensor model."""
        if not 0 <= k < self.n_scans:
            raise IndexError(f"scan {k} out of range for {self.n_scans} scans")
        sensor, scene = self.sensor, self.scene
        pose = self.poses[k]
        rot, origin = pose[:3, :3], pose[:3, 3]
        origins, dirs_w = self.rays(k)
        hits = self._static.cast(origins, dirs_w, sensor.max_range)
        hits.t[~self._free] = 0.0  # stopped by the ego's body: nothing beyond it counts
        owner, agent_rem = self._agent_caster.cast(origin, origins, rot, dirs_w, hits, self._agents_at(k, origin))
        ray = np.flatnonzero(np.isfinite(hits.t) & self._free)
        t, face, who = hits.t[ray], hits.face[ray], owner[ray]
        on_agent = who >= 0
        fs = np.where(on_agent, 0, face)

        semantic = scene.semantic[fs]
        instance = scene.instance[fs]
        agent_class = scene.agent_class[fs]
        remission = np.where(on_agent, agent_rem[ray], scene.remission[fs])
        speed = np.zeros(len(ray), np.float32)
        on_road = np.flatnonzero(~on_agent & (semantic == ROAD))
        if len(on_road):
            rr = ray[on_road]
            xy = np.take(origins, rr, axis=0)[:, :2] + np.take(dirs_w, rr, axis=0)[:, :2] * t[on_road, None]
            semantic[on_road], paint = road_surface(self.grid, self.domain, xy)
            remission[on_road[paint]] = PAINT
        if on_agent.any():
            ids = np.flatnonzero(on_agent)
            for i in np.unique(who[ids]):
                a = self.agents[i]
                sel = ids[who[ids] == i]
                semantic[sel], instance[sel], agent_class[sel] = a.semantic(k), a.instance, a.cls
                speed[sel] = a.v[k]

        rng = np.random.default_rng([*self._noise_key, k])  # per scan: any scan can be cast alone
        # Foliage is porous: the beam returns from somewhere inside the crown, not its hull.
        veg = semantic == VEGETATION
        t[veg] += rng.uniform(0.0, 0.4, int(veg.sum())).astype(np.float32)
        n = hits.normal
        dot = n[:, 0] * dirs_w[:, 0] + n[:, 1] * dirs_w[:, 1] + n[:, 2] * dirs_w[:, 2]
        norm2 = n[:, 0] ** 2 + n[:, 1] ** 2 + n[:, 2] ** 2
        cos_inc = np.abs(dot[ray]) / np.sqrt(np.maximum(norm2[ray], np.float32(1e-24)))
        keep, measured, intensity = sensor.measure(t, remission, cos_inc, self._gain[ray], rng)
        # A few spurious returns (dust, multipath) land short of the true surface.
        outlier = np.zeros(len(ray), bool)
        outlier[rng.integers(0, max(len(ray), 1), rng.binomial(len(ray), OUTLIER_RATE))] = True
        outlier &= keep
        measured[outlier] *= rng.uniform(0.2, 0.9, int(outlier.sum())).astype(np.float32)
        semantic[outlier], instance[outlier], agent_class[outlier], speed[outlier] = OUTLIER, 0, 0, 0.0
        keep &= measured > sensor.min_range * 0.5

        idx = np.flatnonzero(keep)
        # np.take: a row gather several times faster than fancy indexing of (N, 3) arrays.
        points = np.take(self._dirs, ray[idx], axis=0) * measured[idx, None]
        points[:, 2] += self._dz[ray[idx]]
        return RenderedScan(k, float(self.times[k]), points, intensity[idx], semantic[idx], instance[idx],
                            speed[idx], agent_class[idx].astype(np.uint8), pose.copy())
