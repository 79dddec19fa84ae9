"""Front yards of a block side: the property line (hedge, fence, low wall with a fence, or nothing),
fences between neighbouring yards, bushes between the sidewalk and the houses."""

from __future__ import annotations

import numpy as np

from mos4d_bench.sim import shapes
from mos4d_bench.sim.classes import BUILDING, FENCE, VEGETATION
from mos4d_bench.sim.shapes import FOLIAGE
from mos4d_bench.sim.site import Site


def property_line(block: Site, s: int, edge: float, u0: float, u1: float) -> None:
    """A hedge, fence or low wall along the front of a lot, open at the driveways."""
    d, rng = block.d, block.rng
    r = rng.random()
    kind = "hedge" if r < d.hedge_prob else "fence" if r < d.hedge_prob + (1 - d.hedge_prob) * d.fence_prob \
        else "wall" if rng.random() < 0.5 else None
    if kind is None:
        return
    along, _, inward, _ = block.side(s)
    a = abs(edge - block.side(s)[1]) + 0.5
    holes = [(d0, d1) for d0, d1 in block.driveways[s] if d1 > u0 and d0 < u1]
    if rng.random() < 0.5:  # a garden gate
        g = rng.uniform(u0 + 1, max(u0 + 1.1, u1 - 2))
        holes.append((g, g + 1.1))
    pieces, u = [], u0
    for h0, h1 in sorted(holes):
        pieces.append((u, h0))
        u = max(u, h1)
    pieces.append((u, u1))
    h = rng.uniform(*{"hedge": (1.2, 2.4), "fence": (1.0, 1.9), "wall": (0.5, 1.0)}[kind])
    for p0, p1 in pieces:
        if p1 - p0 < 0.8:
            continue
        mid = (p0 + p1) / 2
        x, y = block.xy(s, mid, a)
        z = block.ground_height((x, y)) - 0.05
        yaw = 0.0 if along == 0 else np.pi / 2
        if kind == "hedge":
            depth = rng.uniform(0.6, 1.1)
            x, y = block.xy(s, mid, a + depth / 2 - 0.2)
            block.b.add(shapes.hedge(p1 - p0, h, depth, rng).placed(yaw, (x, y, z)), VEGETATION)
        elif kind == "fence":
            block.b.add(shapes.box((p1 - p0, 0.06, h), (0, 0, h / 2), rng.uniform(0.25, 0.5)).placed(yaw, (x, y, z)),
                       FENCE)
        else:  # a low wall, often with a fence on top
            block.b.add(shapes.box((p1 - p0, 0.25, h), (0, 0, h / 2), rng.uniform(0.3, 0.5)).placed(yaw, (x, y, z)),
                       BUILDING)
            if rng.random() < 0.6:
                f = rng.uniform(0.6, 1.0)
                block.b.add(shapes.box((p1 - p0, 0.05, f), (0, 0, h + f / 2), rng.uniform(0.3, 0.5)).placed(
                    yaw, (x, y, z)), FENCE)

def front_yard(block: Site, s: int, edge: float, u0: float, u1: float, depth: float, density: float = 1.0) -> None:
    """Bushes between the property line and the house: what the street sees of a garden."""
    rng = block.rng
    if depth < 2.0:
        return
    a_edge = abs(edge - block.side(s)[1])
    for _ in range(rng.poisson((u1 - u0) * block.d.bushes_per_1000m2 * density / 40.0)):
        u, a = rng.uniform(u0 + 0.8, u1 - 0.8), a_edge + rng.uniform(1.0, depth - 0.6)
        if block.in_drive(s, np.array([u]))[0]:
            continue
        x, y = block.xy(s, u, a)
        r, rz = rng.uniform(0.5, min(1.4, depth / 2)), rng.uniform(0.5, 1.3)
        z = block.ground_height((x, y))
        block.b.add(shapes.blob((r, r * rng.uniform(0.6, 1.0), rz), (x, y, z + rz * 0.6), FOLIAGE, rng), VEGETATION)

def side_fence(block: Site, s: int, edge: float, u: float, depth: float) -> None:
    """A fence between two front yards, from the property line back to the houses."""
    if block.rng.random() > 0.6 * block.d.fence_prob or depth < 1.5 or u > block.inner_hi[block.side(s)[0]] - 3:
        return
    along, curb, inward, _ = block.side(s)
    a0, a1 = abs(edge - curb) + 0.6, abs(edge - curb) + depth - 0.3
    h = block.rng.uniform(0.9, 1.6)
    x, y = block.xy(s, u, (a0 + a1) / 2)
    yaw = np.pi / 2 if along == 0 else 0.0
    z = block.ground_height((x, y)) - 0.05
    block.b.add(shapes.box((a1 - a0, 0.06, h), (0, 0, h / 2), block.rng.uniform(0.25, 0.5)).placed(yaw, (x, y, z)),
               FENCE)

