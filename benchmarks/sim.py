"""Synthetic-world generation speed: end to end against the ray casting alone, ``hdl64`` at 2048 azimuth steps.

Measures, on one ``urban`` sequence, in one process:

- ``build_s``: laying out the world (streets, ground, scene, traffic) and building the static BVH.
- the ray-casting floor: Embree (embreex) casting exactly the rays of each scan (the same
  per-laser origins and directions) against the static scene, nothing else;
- end to end per scan: cast the scene and the agents, the sensor model, write the
  SemanticKITTI files through SequenceWriter;
- optionally the same with NVIDIA Warp (``warp.mesh_query_ray``, CPU unless CUDA is there);
  Warp's kernel compilation is excluded (it is cached on disk after the first run).

Timings are medians over the scans (wall clock), so a busy neighbour on a shared machine
moves them less; the floor and the end-to-end runs alternate scan by scan, so both see the
same load. The headline is a ratio, which survives a change of machine: the last line is
``scans_per_s=<Embree end to end> ratio_vs_raycast=<end-to-end scans/s over the floor's>``
(goal >= 0.5: the simulator adds at most the casting's own cost on top of it).

    python benchmarks/sim.py [--scans 30] [--azimuth 2048] [--domain urban] [--traffic rich] [--warp]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np
from _common import parse

from mos4d_bench.datasets.writer import SequenceWriter
from mos4d_bench.sim.raycast import CASTERS
from mos4d_bench.sim.world import World


def measure(world: World, engine: str, scans: int) -> tuple[float, float, int]:
    """(median s per end-to-end scan, median s per floor cast, median points per scan)."""
    floor = CASTERS[engine](world.scene.vertices, world.scene.faces)
    floor.cast(*world.rays(0), world.sensor.max_range)  # first call: commit / compile
    end, cast, points = [], [], []
    with tempfile.TemporaryDirectory() as tmp, SequenceWriter(tmp, "00") as writer:
        for k in range(scans):
            origins, dirs = world.rays(k)
            t = time.perf_counter()
            floor.cast(origins, dirs, world.sensor.max_range)
            cast.append(time.perf_counter() - t)
            t = time.perf_counter()
            r = world.render(k)
            writer.add(r.points, r.pose, r.timestamp, remission=r.remission, semantic=r.semantic, instance=r.instance,
                       extras={"speed": r.speed, "agent_class": r.agent_class})
            end.append(time.perf_counter() - t)
            points.append(len(r.points))
    return float(np.median(end)), float(np.median(cast)), int(np.median(points))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=30)
    parser.add_argument("--azimuth", type=int, default=2048)
    parser.add_argument("--domain", default="urban")
    parser.add_argument("--traffic", default="rich")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--warp", action="store_true", help="Also time NVIDIA Warp (pip install warp-lang).")
    args = parse(parser, quick={"scans": 2, "azimuth": 256})

    results = {}
    for engine in ["embree"] + (["warp"] if args.warp else []):
        t0 = time.perf_counter()
        world = World(args.domain, "hdl64", n_scans=args.scans, seed=args.seed, azimuth=args.azimuth, caster=engine,
                      traffic=args.traffic)
        build_s = time.perf_counter() - t0
        scan_s, cast_s, points = measure(world, engine, args.scans)
        results[engine] = (build_s, scan_s, cast_s)
        print(f"{engine}: world {args.domain} ({args.traffic} traffic), {world.sensor.n_beams}x{world.sensor.azimuth} "
              f"= {len(world._dirs)} rays, {len(world.scene.faces)} static triangles, {len(world.agents)} agents; "
              f"build {build_s:.2f} s")
        print(f"{engine}: end to end {1 / scan_s:.1f} scans/s ({scan_s * 1000:.0f} ms/scan median, {points} points), "
              f"casting alone {cast_s * 1000:.0f} ms/scan, ratio {cast_s / scan_s:.2f}")
    build_s, scan_s, cast_s = results["embree"]
    with_build = args.scans / (build_s + args.scans * scan_s)
    print(f"load average {os.getloadavg()[0]:.2f}; scans_per_s_with_build={with_build:.2f}")
    print(f"scans_per_s={1 / scan_s:.2f} ratio_vs_raycast={cast_s / scan_s:.3f}")


if __name__ == "__main__":
    main()
