"""The ``synthetic`` dataset: the project's default benchmark, simulated on first use and cached.

The world is :mod:`mos4d_bench.sim` (a LiDAR driving through procedural streets), written in
the SemanticKITTI layout, so everything downstream reads it like real data.

Splits (ids as in SemanticKITTI, whose validation sequence is 08):
    train 00, 01, 02, 03 / val 08 / test 11, 12, 13, 14 -- all labelled. Models are trained
    on train, anything chosen (a prior, a threshold, a checkpoint) is chosen on val, and
    verdicts are judged on test only.

Presets:
    ``default``: 100 scans per train and val sequence, 200 per test sequence (1300 scans, 10
    or 20 s of driving each) at the sensor's full resolution (``hdl64``: 64 x 2048, about
    110k points per scan). About 3.3 MB per scan on disk (4.3 GB in all) and 5-9 minutes to
    generate on 2 CPU cores; CPU training on the 400 train scans is practical.
    ``tiny``: 16 scans per sequence at 512 azimuth steps (about 31k points per scan); every
    split is there, ~15 s to generate. For tests, CI and the demo.
    ``kitti-like``: the ``default`` world with the ``kitti-like`` traffic preset (SemanticKITTI's
    share of moving points, about 0.24 %, and an ego that drives most of the time).

The cache lives in ``$MOS4D_BENCH_CACHE`` (default ``~/.cache/mos4d-bench``) under
``synthetic/PRESET-DOMAIN-SENSOR-wVERSION-sLAYOUT/``; a generator change bumps
:data:`~mos4d_bench.sim.world.WORLD_VERSION`, a change of splits or sizes
:data:`LAYOUT_VERSION`, and with either the folder. A dataset is
generated into a temporary folder and renamed when complete, so an interrupted run never
leaves a half dataset behind and concurrent first uses do not clash.

Opening it: ``open_sequence(ROOT, "08", format="synthetic")`` where ROOT is ``"default"``
(urban, hdl64), a domain (``"urban"``, ``"park"``), ``"DOMAIN-SENSOR"`` (``"park-vlp16"``),
or an existing folder holding ``sequences/`` (then read as is). ``preset=`` picks the size.

Usage (generates on the first call, then reads the cache)::

    from mos4d_bench.datasets import open_sequence
    from mos4d_bench.datasets.synthetic import default_root

    root = default_root("urban", "hdl64")                      # ROOT/sequences/{00..03,08,11,12}
    val = open_sequence("default", "08", format="synthetic")   # the same data, by name
    tiny = open_sequence("park", "00", format="synthetic", preset="tiny")
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np

from mos4d_bench.datasets.semantickitti import SemanticKittiSequence

SPLITS: dict[str, tuple[str, ...]] = {"train": ("00", "01", "02", "03"), "val": ("08",),
                                      "test": ("11", "12", "13", "14")}
# The test split is larger than the others: verdicts are judged on it, and a table's intervals
# must be narrow enough to decide (issue 16: half-width <= 0.02 IoU on the main table).
PRESETS: dict[str, dict[str, Any]] = {
    "default": {"n_scans": 100, "test_scans": 200, "azimuth": None, "seed": 0},
    "tiny": {"n_scans": 16, "azimuth": 512, "seed": 0},
    # The default's size with SemanticKITTI's traffic: its moving share, the ego driving most of the time.
    "kitti-like": {"n_scans": 100, "test_scans": 200, "azimuth": None, "seed": 0, "traffic": "kitti-like"},
}
# Bumped whenever SPLITS or a preset's sizes change: the cache folder changes with it.
LAYOUT_VERSION = 2
COMPLETE = "COMPLETE.json"


def cache_dir() -> Path:
    """``$MOS4D_BENCH_CACHE``, else ``~/.cache/mos4d-bench``."""
    return Path(os.environ.get("MOS4D_BENCH_CACHE") or Path.home() / ".cache" / "mos4d-bench")


def sequence_ids() -> list[str]:
    return [s for split in SPLITS.values() for s in split]


def scans_per_sequence(preset: str) -> dict[str, int]:
    """How many scans each sequence of a preset has (the test split may be longer)."""
    params = PRESETS[preset]
    return {s: int(params.get("test_scans", params["n_scans"]) if s in SPLITS["test"] else params["n_scans"])
            for s in sequence_ids()}


def cached_root(domain: str = "urban", sensor: str = "hdl64", preset: str = "default") -> Path:
    """Where the synthetic benchmark of these settings lives in the cache (built or not)."""
    from mos4d_bench.sim.world import WORLD_VERSION

    return cache_dir() / "synthetic" / f"{preset}-{domain}-{sensor}-w{WORLD_VERSION}-s{LAYOUT_VERSION}"


def default_root(domain: str = "urban", sensor: str = "hdl64", preset: str = "default", progress: bool = True) -> Path:
    """The SemanticKITTI root of a cached synthetic benchmark, generated on first use.

    Args:
        domain: ``urban`` or ``park``.
        sensor: ``hdl64``, ``hdl32``, ``vlp16`` or ``os128``.
        preset: ``default`` or ``tiny`` (see the module docstring).
        progress: show a progress bar while generating.
    """
    from mos4d_bench.sim import simulate

    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; known: {', '.join(PRESETS)}")
    params = PRESETS[preset]
    target = cached_root(domain, sensor, preset)
    if (target / COMPLETE).is_file():
        return target
    counts = scans_per_sequence(preset)
    if progress:  # a first use builds gigabytes: say so before the work starts
        n = sum(counts.values())
        size = (f"about {n * 3.3 / 1000:.1f} GB, {n / 250:.0f}-{n / 150:.0f} minutes on 2 cores"
                if params["azimuth"] is None else "a few MB, seconds")
        print(f"building the synthetic benchmark (domain {domain}, sensor {sensor}, preset {preset}: "
              f"{n} scans, {size}) into {target}; this happens once", file=sys.stderr, flush=True)
    tmp = target.with_name(f"{target.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        for n_scans in sorted(set(counts.values())):
            simulate(tmp, domain=domain, sensor=sensor, sequences=[s for s, n in counts.items() if n == n_scans],
                     n_scans=n_scans, seed=params["seed"], azimuth=params["azimuth"], progress=progress,
                     traffic=params.get("traffic", "rich"))
        (tmp / COMPLETE).write_text(json.dumps({"preset": preset, "domain": domain, "sensor": sensor, "splits": SPLITS,
                                                "scans": counts, "layout_version": LAYOUT_VERSION, **params},
                                               indent=2) + "\n")
        if target.exists() and not (target / COMPLETE).is_file():
            shutil.rmtree(target, ignore_errors=True)  # a leftover without its marker
        os.replace(tmp, target)
    except OSError:
        if not (target / COMPLETE).is_file():
            raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)  # another process finished first, or we failed
    return target


def names() -> list[str]:
    """The synthetic benchmarks ``--data NAME`` can name: ``[tiny-]DOMAIN[-SENSOR]``, ``default`` and ``tiny``."""
    from mos4d_bench.sim.domains import DOMAINS
    from mos4d_bench.sim.sensor import PROFILES

    found = ["default", "tiny"]
    for prefix in ("", "tiny-"):
        found += [f"{prefix}{d}" for d in DOMAINS] + [f"{prefix}{d}-{s}" for d in DOMAINS for s in PROFILES]
    return found


def parse_name(name: str) -> tuple[str, str, str | None] | None:
    """``"tiny-park-vlp16"`` -> (preset, domain, sensor); None when it names no synthetic benchmark."""
    from mos4d_bench.sim.domains import DOMAINS
    from mos4d_bench.sim.sensor import PROFILES

    preset, rest = ("tiny", name[5:]) if name == "tiny" or name.startswith("tiny-") else (None, name)
    domain, _, sensor = ("urban" if rest in ("", "default") else rest).partition("-")
    if domain not in DOMAINS or (sensor and sensor not in PROFILES):
        return None
    return preset, domain, sensor or None


def resolve_root(root: str | Path, preset: str = "default", sensor: str | None = None) -> Path:
    """A folder with ``sequences/`` as is; else a name of :func:`names` to its cached (or new) folder."""
    path = Path(root)
    if (path / "sequences").is_dir():
        return path
    parsed = parse_name(str(root))
    if parsed is None:
        from mos4d_bench.sim.domains import DOMAINS
        from mos4d_bench.sim.sensor import PROFILES

        raise ValueError(f"synthetic root {str(root)!r} is neither a folder with sequences/ nor a synthetic benchmark "
                         f"name: default, tiny, or [tiny-]DOMAIN[-SENSOR] with DOMAIN one of {', '.join(DOMAINS)} "
                         f"and SENSOR one of {', '.join(PROFILES)} (e.g. park-vlp16)")
    named_preset, domain, named_sensor = parsed
    return default_root(domain, sensor or named_sensor or "hdl64", named_preset or preset)


class SyntheticSequence(SemanticKittiSequence):
    """A sequence of the cached synthetic benchmark (SemanticKITTI layout, simulator extras).

    Args:
        root: ``default``, a domain, ``DOMAIN-SENSOR``, or a folder holding ``sequences/``.
        sequence: e.g. ``"08"``.
        frames: a frame range, as for every reader.
        preset: ``default`` or ``tiny``.
        sensor: overrides the sensor of a named root.
    """

    format = "synthetic"
    named_pose_sources = ("odometry",)

    def __init__(self, root: str | Path, sequence: str | int, frames: Any = None, preset: str = "default",
                 sensor: str | None = None, *, poses_required: bool = True) -> None:
        super().__init__(resolve_root(root, preset, sensor), sequence, frames=frames, poses_required=poses_required)
        parsed = None if (Path(root) / "sequences").is_dir() else parse_name(str(root))
        self.provenance["synthetic"] = {"root_name": str(root), "preset": (parsed and parsed[0]) or preset}
        meta = self.provenance.get("meta") or {}
        if isinstance(self.provenance.get("pose_source"), dict) and meta.get("pose_source"):
            self.provenance["pose_source"].setdefault("kind", meta["pose_source"])  # "ground truth" or odometry

    def named_poses(self, name: str) -> tuple[np.ndarray, dict[str, Any]]:
        """``"odometry"``: the poses ``mos4d-bench simulate --pose-noise`` writes, made from the true ones.

        The simulator's drift and jitter (:func:`~mos4d_bench.sim.generate.odometry_poses`) with its
        seed, integrated from the sequence's first scan, so one cached world serves both.
        """
        if name != "odometry":
            return super().named_poses(name)
        from mos4d_bench.datasets.kitti_io import camera_to_lidar_poses, read_calib, read_poses
        from mos4d_bench.sim.generate import ODOMETRY, odometry_poses
        from mos4d_bench.sim.world import sequence_number

        meta = self.provenance.get("meta") or {}
        if meta.get("pose_source", "ground truth") != "ground truth":
            raise ValueError(f"{self.folder}: its poses are already {meta['pose_source']!r}, not the ground truth "
                             "that 'odometry' perturbs")
        path = self.folder / "poses.txt"
        truth = camera_to_lidar_poses(read_poses(path, len(read_poses(path, 1))),
                                      read_calib(self.folder / "calib.txt")["Tr"])
        seed = int(meta.get("seed", 0))
        rng = np.random.default_rng([seed, sequence_number(self.name), 99])
        poses = odometry_poses(truth, rng)[self.frames]
        return poses, {"source": "odometry", "kind": ODOMETRY, "seed": seed, "file": str(path),
                       "note": "simulated odometry drift and jitter on the true poses"}
