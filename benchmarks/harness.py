"""Harness overhead and memory, measured (never asserted in tests).

1. Per-step cost of env + scorer next to a bare numpy reference: the wall time of
   ``ReplayEnv.step`` (validation, online scoring with range/speed/class breakdowns,
   finalisation, the next observation) on 120k-point scans (scores of the ``static``
   method, and every other scan one point in seven predicted moving, so that TP and FP
   counting run), and right after it, on the same arrays, the same job done the plain
   numpy way: check the scores (1-D, length, within [0, 1]), binarise them and count TP /
   FP / FN of the moving class inside the evaluation range per range, speed and
   agent-class bin (asserted equal to the scorer's tables). ``overhead_ratio`` is the
   median per-step ratio of the two (goal <= 1.5); ``overhead_ratio_vs_totals`` the same
   over a stricter reference that counts the totals only (no breakdowns).
2. Peak RSS of a full run (runner, env, scorer, per-scan CSV) over a 200-scan and a
   2000-scan sequence, each in a fresh process. Target: within 50 MB of each other
   (memory is O(horizon), not O(sequence)).

Scans are generated in memory (a few base scans reused, ~5% moving points, speed and
agent-class extras as the synthetic world writes them), so neither disk reads nor the
sequence itself enter the figures. The last line is
``overhead_ratio=<r> rss_delta_mb=<MB> overhead_ratio_vs_totals=<r> overhead_ms_p50=<ms> reference_ms_p50=<ms>``.

    python benchmarks/harness.py [--points 120000] [--steps 300]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time

import numpy as np
from _common import finish, header, paired_ratio, parse

from mos4d_bench.datasets.base import Sequence
from mos4d_bench.env import ReplayEnv
from mos4d_bench.runner import run
from mos4d_bench.scoring.latency import peak_rss_mb
from mos4d_bench.types import AGENT_CLASSES, RANGE_BINS, SPEED_BINS, Scan


class InMemorySequence(Sequence):
    """``n_scans`` scans cycled from ``n_base`` generated ones; nothing is read from disk."""

    format = "in-memory"

    def __init__(self, n_scans: int, n_points: int = 120_000, n_base: int = 4, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self._base = []
        for _ in range(n_base):
            # One (M, 4) buffer with x, y, z and remission views, as the readers return a .bin.
            raw = rng.uniform(-60, 60, (n_points, 4)).astype(np.float32)
            raw[:, 2] *= 0.05
            raw[:, 3] = rng.random(n_points)
            points, remission = raw[:, :3], raw[:, 3]
            labels = np.zeros(n_points, np.int8)
            labels[rng.random(n_points) < 0.05] = 1
            labels[rng.random(n_points) < 0.02] = -1
            speed = np.where(labels == 1, rng.uniform(0.5, 15, n_points), 0.0).astype(np.float32)
            agent = np.where(labels == 1, rng.integers(1, 6, n_points), 0).astype(np.uint8)
            self._base.append((points, remission, labels, speed, agent))
        poses = np.tile(np.eye(4), (n_scans, 1, 1))
        poses[:, 0, 3] = np.arange(n_scans) * 1.0
        super().__init__("mem", list(range(n_scans)), poses, np.arange(n_scans) * 0.1, None,
                         {"root": None, "pose_source": "generated"})

    @property
    def has_labels(self) -> bool:
        return True

    def _load(self, i: int, pose: np.ndarray, timestamp: float) -> Scan:
        points, remission, labels, speed, agent = self._base[i % len(self._base)]
        return Scan(index=i, timestamp=timestamp, points=points, remission=remission, pose=pose, labels=labels,
                    extras={"speed": speed, "agent_class": agent})


def reference_step(scores: np.ndarray, scan: Scan, max_range: float) -> dict[str, np.ndarray]:
    """What the env's scorer computes for one scan, the plain numpy way: validate, binarise, and count
    TP / FP / FN of the moving class inside the evaluation range, per range, speed and agent-class bin.

    Returns the (bins, 3) TP/FP/FN table of each breakdown (the scorer's ``online_breakdown`` rows).
    """
    if scores.ndim != 1 or len(scores) != len(scan.labels):
        raise ValueError("scores must be (M,)")
    if not (scores.min() >= 0 and scores.max() <= 1):  # NaN fails too
        raise ValueError("scores must lie in [0, 1]")
    moving = scores > 0.5
    points, labels = scan.points, scan.labels
    r = np.sqrt(points[:, 0] ** 2 + points[:, 1] ** 2 + points[:, 2] ** 2)
    inside = r < max_range
    truth = (labels == 1) & inside
    masks = (moving & truth, moving & (labels == 0) & inside, ~moving & truth)  # TP, FP, FN
    bins = {"range_m": (np.digitize(r, RANGE_BINS[1:-1]), len(RANGE_BINS) - 1),
            "speed_mps": (np.digitize(scan.extras["speed"], SPEED_BINS[1:-1]), len(SPEED_BINS) - 1),
            "agent_class": (scan.extras["agent_class"], len(AGENT_CLASSES))}
    return {name: np.stack([np.bincount(b[m], minlength=n) for m in masks], axis=1) for name, (b, n) in bins.items()}


def totals_step(scores: np.ndarray, points: np.ndarray, labels: np.ndarray, max_range: float) -> tuple[int, int, int]:
    """The least a harness does per scan: validate, binarise, count TP / FP / FN within range (no breakdowns)."""
    if scores.ndim != 1 or len(scores) != len(labels):
        raise ValueError("scores must be (M,)")
    if not (scores.min() >= 0 and scores.max() <= 1):
        raise ValueError("scores must lie in [0, 1]")
    moving = scores > 0.5
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    inside = x * x + y * y + z * z < max_range * max_range
    truth = (labels == 1) & inside
    tp = int(np.count_nonzero(moving & truth))
    return tp, int(np.count_nonzero(moving & (labels == 0) & inside)), int(np.count_nonzero(truth)) - tp


def step_overhead(n_points: int, n_steps: int, max_range: float = 50.0) -> dict[str, np.ndarray]:
    """Wall times (ms) of each ``env.step`` and of the two references on the same scan."""
    env = ReplayEnv(sequence=InMemorySequence(n_steps, n_points), max_range=max_range)
    obs, _ = env.reset()
    env_ms, ref_ms, totals_ms = [], [], []
    tables = env.scorer.online_breakdown.tables
    while True:
        scan = env._scan
        before = {k: v.copy() for k, v in tables.items()}
        action = np.zeros(len(obs["points"]), np.float32)  # what `static` returns
        if len(env_ms) % 2:  # every other scan with moving predictions, so that FP and TP counting run too
            action[::7] = 1.0
        t0 = time.perf_counter()
        obs, _, terminated, _, info = env.step(action)
        t1 = time.perf_counter()
        counts = reference_step(action, scan, max_range)
        t2 = time.perf_counter()
        totals = totals_step(action, scan.points, scan.labels, max_range)
        t3 = time.perf_counter()
        for name, table in counts.items():  # the same job, the same answer
            np.testing.assert_array_equal(table, tables[name] - before[name])
        assert totals == tuple(info["online"][k] for k in ("tp", "fp", "fn"))
        env_ms.append(t1 - t0)
        ref_ms.append(t2 - t1)
        totals_ms.append(t3 - t2)
        if terminated:
            break
    return {"env": np.asarray(env_ms) * 1e3, "reference": np.asarray(ref_ms) * 1e3,
            "totals": np.asarray(totals_ms) * 1e3}


def child_rss(n_scans: int, n_points: int) -> None:
    """Run ``static`` over an in-memory sequence in this process; print its peak RSS as JSON."""
    before = peak_rss_mb()
    seq = InMemorySequence(n_scans, n_points)
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        summary = run("static", seq, out=out)
        wall = time.perf_counter() - t0
    print(json.dumps({"n_scans": n_scans, "peak_rss_mb": peak_rss_mb(), "rss_at_start_mb": before,
                      "wall_s": wall, "n_scored": summary["n_scans"]}))


def measure_rss(n_scans: int, n_points: int) -> dict:
    out = subprocess.run([sys.executable, __file__, "--child-rss", str(n_scans), "--points", str(n_points)],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=120_000)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--child-rss", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--rss-scans", default="200,2000", help=argparse.SUPPRESS)
    args = parse(parser, quick={"points": 5000, "steps": 10, "rss_scans": "5,20"})
    if args.child_rss is not None:
        child_rss(args.child_rss, args.points)
        return
    header()
    ms = step_overhead(args.points, args.steps)
    for name, t in (("env+scorer step", ms["env"]), ("bare numpy reference, same counting", ms["reference"]),
                    ("bare numpy, totals only (no breakdowns)", ms["totals"])):
        print(f"{name}, {args.points} points/scan, {len(t)} steps: p50 {np.median(t):.3f} ms, "
              f"mean {t.mean():.3f} ms, p90 {np.percentile(t, 90):.3f} ms, max {t.max():.3f} ms")
    small, large = (measure_rss(int(n), args.points) for n in args.rss_scans.split(","))
    for r in (small, large):
        print(f"run static over {r['n_scans']} in-memory scans: peak RSS {r['peak_rss_mb']:.1f} MB "
              f"({r['wall_s']:.1f} s, {r['n_scored']} scans scored)")
    delta = large["peak_rss_mb"] - small["peak_rss_mb"]
    finish(overhead_ratio=paired_ratio(list(ms["env"]), list(ms["reference"])), rss_delta_mb=round(delta, 1),
           overhead_ratio_vs_totals=paired_ratio(list(ms["env"]), list(ms["totals"])),
           overhead_ms_p50=float(np.median(ms["env"])), reference_ms_p50=float(np.median(ms["reference"])))


if __name__ == "__main__":
    main()
