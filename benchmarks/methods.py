"""Every registered non-oracle method timed side by side: the same HDL-64E scans, interleaved, 1 and 2 torch threads.

The scans are the synthetic urban test sequence 11 when the default world is cached (``--data
default``), else a short HDL-64E sequence simulated into a temporary folder (full resolution, 2048
azimuth steps, ~120k points), or any ``--data ROOT``. Each method runs with its defaults (learned
ones with their shipped weights), one instance per torch thread count, all in this process.
Per scan every instance takes its step in turn: the instances of one thread count together (the
thread pool resized, and a small product run, before them, untimed: a resize would otherwise
land in the first step after it), the thread counts alternating which goes first, each group
starting one further along its list each scan, so a change in the machine's load falls on all
of them alike. Each step is timed as the runner
times it: wall clock (``perf_counter``, CUDA synchronised) and the process's CPU time (all
threads, so CPU above wall means the threads ran in parallel). The first ``--warmup`` scans are
stepped but not counted (windows filling, first allocations).

Headline: every method's p50 wall time as a ratio to the fastest learned method (one with a
trainer) at 1 thread. Not ``static``: its step is ~0.05 ms of array allocation, so ratios to it
would measure timer noise and the allocator; the learned methods' steps are hundreds of ms, so
ratios between them are stable under load and are the comparison the leaderboard tables need.

    python benchmarks/methods.py [--data default --format synthetic --sequence 11] [--scans 10]
                                 [--warmup 2] [--threads 1,2] [--method SPEC ...]
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
import torch
from _common import parse

from mos4d_bench.checks import method_availability
from mos4d_bench.datasets import open_sequence
from mos4d_bench.datasets.synthetic import COMPLETE, PRESETS, cached_root
from mos4d_bench.env import ReplayEnv
from mos4d_bench.method import available_methods, make_method, method_class
from mos4d_bench.scoring.latency import LatencyRecorder, load_average
from mos4d_bench.seeding import seed_everything
from mos4d_bench.sim import simulate
from mos4d_bench.sim.world import WORLD_VERSION


def default_specs() -> list[str]:
    """Every registered method that is no oracle and can run here (learned ones need their weights)."""
    specs = []
    for name in sorted(available_methods()):
        ok, reason = method_availability(name)
        if not ok:
            print(f"{name:<10} skipped: {reason}")
        elif not method_class(name).oracle:
            specs.append(name)
    return specs


def open_scans(args: argparse.Namespace, tmp: str):
    """The sequence to time on, and a line saying what it is."""
    n = args.warmup + args.scans
    if args.data not in (None, "default"):
        seq = open_sequence(args.data, args.sequence, format=args.format, frames=(0, n))
        return seq, f"{args.data} ({args.format}) sequence {args.sequence}"
    cached = cached_root("urban", "hdl64", "default")
    if args.azimuth is None and (cached / COMPLETE).is_file():
        return (open_sequence(cached, args.sequence, format="synthetic", frames=(0, n)),
                f"synthetic default world (v{WORLD_VERSION}) sequence {args.sequence}")
    simulate(tmp, domain="urban", sensor="hdl64", sequences=[args.sequence], n_scans=n,
             seed=PRESETS["default"]["seed"], azimuth=args.azimuth, progress=False)
    return open_sequence(tmp, args.sequence, format="synthetic"), f"{n} simulated urban hdl64 scans (world not cached)"


def observation(scan) -> dict:
    """What ReplayEnv hands a method for this scan (points x, y, z, remission; pose; timestamp; index)."""
    return {"points": scan.points4(), "pose": np.array(scan.pose, np.float64),
            "timestamp": np.array(scan.timestamp, np.float64), "scan_index": np.int64(scan.index)}


class Timed:
    """One method instance run at one torch thread count."""

    def __init__(self, spec: str, threads: int) -> None:
        self.spec, self.threads = spec, threads
        self.method = make_method(spec)
        self.learned = type(self.method).trainer is not None
        self.cuda = str(self.method.device).startswith("cuda")
        self.recorder = LatencyRecorder()

    @property
    def key(self) -> str:
        return f"{self.spec.replace(':', '_').replace(',', '_').replace('=', '')}_t{self.threads}"

    def step(self, obs: dict, counted: bool) -> None:
        t0, c0 = time.perf_counter(), time.process_time()
        self.method.step(obs)
        if self.cuda:
            torch.cuda.synchronize()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if counted:
            self.recorder.add(wall, cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default=None, help="a dataset root (default: the cached synthetic default world)")
    parser.add_argument("--format", default="semantickitti", help="dataset format of --data")
    parser.add_argument("--sequence", default="11", help="sequence (default: the synthetic test sequence 11)")
    parser.add_argument("--scans", type=int, default=10, help="timed scans")
    parser.add_argument("--warmup", type=int, default=2, help="scans stepped before timing starts")
    parser.add_argument("--threads", default="1,2", help="torch thread counts, each with its own instances")
    parser.add_argument("--method", action="append", help="a method spec (repeatable; default: every non-oracle one)")
    parser.add_argument("--azimuth", type=int, default=None, help="azimuth steps of simulated scans (default: 2048)")
    args = parse(parser, quick={"scans": 1, "warmup": 1, "threads": "1", "azimuth": 256})
    specs = args.method or default_specs()
    threads = [int(t) for t in args.threads.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        seq, where = open_scans(args, tmp)
        info = ReplayEnv(sequence=seq).sequence_info
        runs = [Timed(spec, t) for t in threads for spec in specs]
        for timed in runs:
            seed_everything(0)
            timed.method.reset(info)
        load_start = load_average()
        print(f"{where}: {len(seq)} scans ({args.warmup} warm-up), ~{len(seq[0])} points per scan; "
              f"methods {', '.join(specs)}; torch threads {threads}; load {load_start}")
        for k, scan in enumerate(seq):
            obs = observation(scan)
            for t in threads[k % len(threads):] + threads[:k % len(threads)]:
                group = [r for r in runs if r.threads == t]
                torch.set_num_threads(t)
                torch.ones(256, 256) @ torch.ones(256, 256)  # the pool at its new size before any timed step
                for timed in group[k % len(group):] + group[:k % len(group)]:
                    timed.step({**obs, "points": obs["points"].copy()}, counted=k >= args.warmup)
            print(f"scan {k + 1}/{len(seq)}", flush=True)
    load_end = load_average()
    learned = [r for r in runs if r.learned and r.threads == min(threads)]
    reference = min(learned or runs, key=lambda r: r.recorder.summary()["latency_ms_p50"])
    ref_ms = reference.recorder.summary()["latency_ms_p50"]
    figures = {}
    print(f"\n{'method':<22} {'wall p50':>9} {'p90':>9} {'mean':>9} {'CPU p50':>9} {'CPU/wall':>8} {'ratio':>7}")
    for r in runs:
        wall, cpu = r.recorder.summary(), r.recorder.cpu_summary()
        ratio = wall["latency_ms_p50"] / ref_ms
        share = cpu["cpu_ms_p50"] / wall["latency_ms_p50"]
        print(f"{r.spec + f' ({r.threads} thr)':<22} {wall['latency_ms_p50']:9.2f} {wall['latency_ms_p90']:9.2f} "
              f"{wall['latency_ms_mean']:9.2f} {cpu['cpu_ms_p50']:9.2f} {share:8.2f} {ratio:7.3g}")
        figures[f"p50_ms_{r.key}"] = f"{wall['latency_ms_p50']:.4g}"
        figures[f"cpu_ms_{r.key}"] = f"{cpu['cpu_ms_p50']:.4g}"
        figures[f"ratio_{r.key}"] = f"{ratio:.3g}"
    print(f"ms per step; ratio = p50 / p50 of {reference.key} (the fastest learned method at {reference.threads} "
          f"thread{'s' if reference.threads > 1 else ''}); load {load_start} -> {load_end}")
    p50 = {r.key: r.recorder.summary()["latency_ms_p50"] for r in runs}
    if "semantic-movable_t1" in p50 and "lmnet_t1" in p50:  # two SalsaNext-sized range-image networks
        figures["semantic_vs_lmnet"] = f"{p50['semantic-movable_t1'] / p50['lmnet_t1']:.3g}"
    print(" ".join([f"reference={reference.key}", *(f"{k}={v}" for k, v in figures.items()),
                    f"load_start={load_start}", f"load_end={load_end}"]))


if __name__ == "__main__":
    main()
