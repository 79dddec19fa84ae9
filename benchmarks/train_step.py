"""The 4DMOS training step at N = 10, voxel 0.1 m (the paper's) next to N = 5, voxel 0.2 m (the shipped
weights'), on the current default synthetic world, and what that means for a CPU training budget.

Each configuration runs the trainer's own step (``methods/mos4d``: windows from the loader, read
once, stacked, augmented and prefetched in the loader's thread; ``forward_points``; BCE on the
moving logit; Adam), alternately one step each, on random windows of the training sequences
00-03 (the same windows for both). Printed per configuration: the median wall time of a step,
the time the step waited for its window (what the prefetch did not hide), points and voxels per
window, and the steps a 3.5 hour sitting holds (validation, which the trainer runs once per
epoch, is left out).

The last line is ``step_ratio=<r> step_s_n10_v01=<s> step_s_n5_v02=<s> steps_3h30_n10_v01=<n>
steps_3h30_n5_v02=<n> ...``, ``r`` the median per-pair ratio of the first configuration's step
over the second's.

    python benchmarks/train_step.py [--steps 6] [--threads 2]
"""

# ruff: noqa: E402
import os

# Spinning OpenMP workers stall when the machine is shared and they are descheduled: waiting threads sleep.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import statistics
import time

import numpy as np
import torch
from _common import finish, header, paired_ratio, parse

from mos4d_bench.datasets import open_sequence
from mos4d_bench.methods.mos4d.loader import ScanCache, augment, prefetch, window_sample
from mos4d_bench.methods.mos4d.method import moving_logit
from mos4d_bench.methods.mos4d.network import MinkUNet14, forward_points, voxelize

CONFIGS = {"n10_v01": {"n_scans": 10, "voxel_size": 0.1, "max_range": 50.0},
           "n5_v02": {"n_scans": 5, "voxel_size": 0.2, "max_range": 35.0}}
SITTING_S = 3.5 * 3600


class Run:
    """One configuration's model, optimiser and prefetched windows."""

    def __init__(self, name: str, cfg: dict, seqs: list, ends: list[tuple[int, int]], seed: int) -> None:
        self.name, self.cfg, self.seqs = name, cfg, seqs
        torch.manual_seed(seed)
        self.model = MinkUNet14().train()
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=1e-3, weight_decay=1e-4)
        self.cache, self.rng = ScanCache(), np.random.default_rng(seed)
        self.prep_s: list[float] = []
        self.windows = prefetch(self._prepare, ends)
        self.step_s: list[float] = []
        self.wait_s: list[float] = []
        self.points: list[int] = []
        self.voxels: list[int] = []

    def _prepare(self, item: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        t0 = time.perf_counter()
        k, end = item
        points, labels = window_sample(self.seqs[k], end, self.cfg["n_scans"], 1, self.cfg["max_range"], True,
                                       self.cache)
        out = augment(points, self.rng), labels
        self.prep_s.append(time.perf_counter() - t0)
        return out

    def step(self, record: bool = True) -> None:
        t0 = time.perf_counter()
        points, labels = next(self.windows)
        t1 = time.perf_counter()
        target = torch.from_numpy(labels.astype(np.float32))
        logit = moving_logit(forward_points(self.model, torch.from_numpy(points), self.cfg["voxel_size"]))
        mask = torch.from_numpy(labels >= 0)
        loss = torch.nn.functional.binary_cross_entropy_with_logits(logit[mask], target[mask])
        self.optimizer.zero_grad()
        loss.backward()
        self.optimizer.step()
        t2 = time.perf_counter()
        if record:
            self.step_s.append(t2 - t0)
            self.wait_s.append(t1 - t0)
            self.points.append(len(points))
            self.voxels.append(len(voxelize(torch.from_numpy(points), self.cfg["voxel_size"])[0]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=6, help="timed steps per configuration (after one warm-up)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--preset", default="default", help="the synthetic world's preset (tiny: small scans)")
    args = parse(parser, quick={"steps": 1, "preset": "tiny"})
    torch.set_num_threads(args.threads)
    header(f"torch {torch.__version__}, {torch.get_num_threads()} threads, "
           f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}")
    seqs = [open_sequence("default", s, format="synthetic", preset=args.preset) for s in ("00", "01", "02", "03")]
    print(f"default synthetic world {seqs[0].provenance.get('root')}: {sum(len(s) for s in seqs)} training scans")
    first = max(c["n_scans"] for c in CONFIGS.values()) - 1
    ends = [(k, i) for k, s in enumerate(seqs) for i in range(first, len(s))]
    rng = np.random.default_rng(args.seed)
    order = [ends[j] for j in rng.permutation(len(ends))[: args.steps + 1]]
    runs = [Run(name, cfg, seqs, order, args.seed) for name, cfg in CONFIGS.items()]
    for run in runs:
        run.step(record=False)  # warm-up: first reads, allocator, lazy inits
    for _ in range(args.steps):
        for run in runs:
            run.step()
    figures: dict[str, float | int] = {"step_ratio": paired_ratio(runs[0].step_s, runs[1].step_s)}
    for run in runs:
        step = statistics.median(run.step_s)
        steps = int(SITTING_S / step)
        print(f"{run.name} ({run.cfg}): step median {step:.2f} s (min {min(run.step_s):.2f}, "
              f"max {max(run.step_s):.2f}), "
              f"waiting for the window {statistics.median(run.wait_s) * 1e3:.0f} ms of it (window preparation "
              f"{statistics.median(run.prep_s) * 1e3:.0f} ms), {statistics.median(run.points):.0f} points and "
              f"{statistics.median(run.voxels):.0f} voxels per window; {3600 / step:.0f} steps per hour, "
              f"{steps} in 3.5 h")
        figures[f"step_s_{run.name}"] = step
        figures[f"steps_3h30_{run.name}"] = steps
        figures[f"voxels_{run.name}"] = round(statistics.median(run.voxels))
    finish(**figures)


if __name__ == "__main__":
    main()
