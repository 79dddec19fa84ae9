"""Agents: the things that move (or could). Cars, trucks, buses, cyclists and pedestrians.

An agent follows a path with an arc length ``s`` and speed ``v`` per scan, from
:mod:`mos4d_bench.sim.motion`. Its label in a scan follows the speed rule: moving when
``v > MOVING_SPEED`` at that scan's time, else its static class. An agent keeps one
instance id for the whole sequence, standing or moving.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mos4d_bench.labels import ID
from mos4d_bench.sim import shapes
from mos4d_bench.sim.route import Path
from mos4d_bench.sim.shapes import Mesh

MOVING_SPEED = 0.1  # m/s: the moving label's threshold
GAIT_PHASES = 8  # body poses per gait cycle of walkers and riders

CAR, TRUCK, BUS, CYCLIST, PEDESTRIAN = 1, 2, 3, 4, 5  # indices into types.AGENT_CLASSES
# (static, moving) SemanticKITTI ids per agent class.
SEMANTIC = {CAR: (ID["car"], ID["moving-car"]), TRUCK: (ID["truck"], ID["moving-truck"]),
            BUS: (ID["bus"], ID["moving-bus"]), CYCLIST: (ID["bicyclist"], ID["moving-bicyclist"]),
            PEDESTRIAN: (ID["person"], ID["moving-person"])}
SEMANTIC_TABLE = np.zeros((6, 2), np.uint16)
for _k, _ids in SEMANTIC.items():
    SEMANTIC_TABLE[_k] = _ids


@dataclass
class Agent:
    """One agent and its motion.

    Attributes:
        instance: SemanticKITTI instance id, constant over the sequence.
        cls: agent class (1 car ... 5 pedestrian).
        path: where it goes.
        length: along-path extent (m), for following distances.
        body: rigid mesh of a vehicle, or None for an animated cyclist/pedestrian.
        look: (height, width, cloth, frame) of an animated agent.
        s, v: arc length and speed per scan.
        xy, yaw: position and heading per scan (from :meth:`track`).
    """

    instance: int
    cls: int
    path: Path
    length: float
    body: Mesh | None = None
    look: tuple[float, float, float, float] = (1.75, 0.45, 0.3, 0.3)
    s: np.ndarray | None = None
    v: np.ndarray | None = None
    xy: np.ndarray | None = None
    yaw: np.ndarray | None = None

    def track(self) -> None:
        """Position (n, 2) and heading (n,) per scan from ``s``; call once after the motion is set."""
        self.xy = self.path.position(self.s)
        a, b = self.path.position(self.s - 0.5), self.path.position(self.s + 0.5)
        # Headings from a chord follow the rounded corners smoothly.
        self.yaw = np.arctan2(b[:, 1] - a[:, 1], b[:, 0] - a[:, 0])

    def pose_key(self, k: int) -> int:
        """Which of the agent's body poses it shows at scan ``k``: 0 for a rigid body or
        standing still, else one of :data:`GAIT_PHASES` steps of its gait cycle."""
        if self.body is not None or self.v[k] <= MOVING_SPEED:
            return 0
        stride = 2.8 if self.cls == PEDESTRIAN else 2.1  # m per gait / pedal cycle
        return 1 + int(self.s[k] / stride * GAIT_PHASES) % GAIT_PHASES

    def local_mesh(self, key: int) -> Mesh:
        """The agent's mesh in its own frame for a :meth:`pose_key`."""
        if self.body is not None:
            return self.body
        height, width, cloth, frame = self.look
        phase = 2 * np.pi * (key - 1) / GAIT_PHASES if key else 0.0
        if self.cls == PEDESTRIAN:
            return shapes.pedestrian(height, width, phase=phase, swing=0.45 if key else 0.0, cloth=cloth)
        return shapes.cyclist(phase=phase, cloth=cloth, frame=frame)

    def radius(self) -> float:
        """Radius of a sphere around the agent's origin that holds its mesh."""
        v = self.local_mesh(0).vertices
        return float(np.linalg.norm(v, axis=1).max()) + 0.3

    def semantic(self, k: int) -> int:
        return int(SEMANTIC[self.cls][int(self.v[k] > MOVING_SPEED)])


def animated_look(cls: int, rng: np.random.Generator) -> tuple[float, float, float, float]:
    """Body size and clothing/frame reflectivity of a pedestrian or cyclist."""
    height = rng.uniform(1.55, 1.92) if cls == PEDESTRIAN else 1.75
    return (height, rng.uniform(0.4, 0.52), rng.uniform(0.12, 0.6), rng.uniform(0.2, 0.6))
