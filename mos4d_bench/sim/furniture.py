"""Street furniture of a block side: street trees (and shrubs in the verge), lamp posts, signs, parked
bicycles and motorcycles, bins and utility cabinets (SemanticKITTI's other-object)."""

from __future__ import annotations

import numpy as np

from mos4d_bench.sim import shapes
from mos4d_bench.sim.classes import BICYCLE, MOTORCYCLE, OTHER_OBJECT, POLE, TRAFFIC_SIGN, VEGETATION
from mos4d_bench.sim.facades import axis_box
from mos4d_bench.sim.shapes import METAL
from mos4d_bench.sim.site import Site


def furnish(block: Site, s: int) -> None:
    """Street trees (in the verge if there is one), lamp posts, signs, bicycles, motorcycles, bins."""
    d, rng, bg = block.d, block.rng, block.bg
    along, _, inward, _ = block.side(s)
    u0, u1 = block.lo[along] + 6, block.hi[along] - 6
    yaw = 0.0 if along == 0 else np.pi / 2

    def at(u, a):
        x, y = block.xy(s, u, a)
        return np.array([x, y, block.top(s, u, a)])

    if d.street_tree_spacing > 0:
        a_tree = bg.verge / 2 if bg.verge > 0 else 0.7
        spacing = d.street_tree_spacing * rng.uniform(0.8, 1.2)
        for u in np.arange(u0 + rng.uniform(0, 4), u1, spacing):
            u = u + rng.normal(0, 0.5)
            if not block.in_drive(s, np.array([u]))[0]:
                block.tree(at(u, a_tree), rng.uniform(2.0, 3.5))
            # Shrubs planted in the verge between the street trees.
            if bg.verge > 0.9 and rng.random() < 0.5:
                m = u + spacing / 2
                if not block.in_drive(s, np.array([m - 2, m + 2])).any():
                    shrub = shapes.hedge(rng.uniform(2.0, 4.0), rng.uniform(0.5, 1.1), bg.verge * 0.6, rng)
                    block.b.add(shrub.placed(yaw, at(m, bg.verge / 2) - (0, 0, 0.05)), VEGETATION)
    for u in np.arange(u0 + rng.uniform(0, 10), u1, rng.uniform(30, 45)):
        p, h = at(u, 0.35), rng.uniform(6, 9)
        block.b.add(shapes.cylinder(0.09, h, p, METAL, sections=8), POLE)
        arm = np.zeros(3)
        arm[along], arm[1 - along], arm[2] = 0.15, 1.6, 0.15
        c = p.copy()
        c[1 - along] -= inward * 0.7
        c[2] += h - 0.1
        block.b.add(shapes.box(arm, c, METAL), POLE)
    for _ in range(int(rng.random() < 0.5) + int(rng.random() < 0.3)):
        pole, plate = shapes.sign(rng.uniform(2.2, 3.0), rng.uniform(0.5, 0.8))
        u = (u1 + 3) if inward > 0 and rng.random() < 0.6 else rng.uniform(u0, u1)
        facing = np.arctan2(*(np.eye(2)[along] * -inward)[::-1])
        block.b.add(pole.placed(facing, at(u, 0.4)), POLE)
        block.b.add(plate.placed(facing, at(u, 0.4)), TRAFFIC_SIGN)
    if d.parking_width > 0:
        for _ in range(rng.poisson(0.7)):  # bicycles leaning on the facade side of the sidewalk
            block.b.add(shapes.bicycle(rng.uniform(0.2, 0.5)).placed(yaw, at(rng.uniform(u0, u1), bg.ring - 0.5)),
                       BICYCLE)
        for _ in range(rng.poisson(0.25)):
            paint = float(rng.choice([0.08, 0.3, 0.6]))
            block.b.add(shapes.motorcycle(paint).placed(yaw, at(rng.uniform(u0, u1), bg.ring - 0.7)), MOTORCYCLE)
    for _ in range(rng.poisson(1.2)):  # bins, utility cabinets: SemanticKITTI's other-object
        u = rng.uniform(u0, u1)
        if rng.random() < 0.7:
            size, rem = (0.6, 0.6, 1.05), rng.uniform(0.08, 0.35)
        else:
            size, rem = (1.0, 0.45, 1.3), rng.uniform(0.3, 0.5)
        p = at(u, bg.ring - 0.45)
        block.b.add(axis_box(along, (u - size[0] / 2, u + size[0] / 2),
                            (p[1 - along] - size[1] / 2, p[1 - along] + size[1] / 2), (p[2], p[2] + size[2]), rem),
                   OTHER_OBJECT)
