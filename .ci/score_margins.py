#!/usr/bin/env python3
"""Why the golden tolerances of the learned methods are what they are (see TOLERANCE in .ci/smoke.py).

For each method, on the CI smoke suite's scans: run it with 1 and with 2 torch threads (another
summation order, as another CPU's kernels give), report the largest change of any final score, the
points whose final label flips, and how many points sit within 1e-6 ... 1e-3 of the 0.5 threshold
(where a score change that large could flip them), beside the suite's TP / FP / FN.

    python .ci/score_margins.py [mos4d lmnet sceneflow]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

from mos4d_bench.datasets import open_sequence
from mos4d_bench.env import ReplayEnv
from mos4d_bench.method import make_method
from mos4d_bench.seeding import seed_everything
from mos4d_bench.suites import expand_cells, load_suite
from mos4d_bench.types import StepOutput

SUITE = Path(__file__).resolve().parents[1] / "suites" / "ci-smoke-v1.toml"


def final_scores(spec: str, seq, max_range: float) -> dict[int, np.ndarray]:
    """Each scan's last scores (its own step's, or the last revision before it left the horizon)."""
    method = make_method(spec)
    env = ReplayEnv(sequence=seq, horizon=method.horizon, max_range=max_range, method_name=method.name)
    seed_everything(0)
    method.reset(env.sequence_info)
    final: dict[int, np.ndarray] = {}
    obs, _ = env.reset(seed=0)
    while True:
        if env.flushing:
            action = StepOutput(np.zeros(0, np.float32), method.flush())
        else:
            action = method.step(obs)
            final[int(obs["scan_index"])] = np.asarray(action.scores, np.float64)
        for k, v in action.revisions.items():
            final[int(k)] = np.asarray(v, np.float64)
        obs, _, done, _, _ = env.step(action)
        if done:
            return final


def main(specs: list[str]) -> None:
    suite = load_suite(SUITE)
    ds = expand_cells(suite, "/tmp/unused")[0].dataset
    max_range = suite.evaluation.max_range
    for spec in specs:
        runs = {}
        for threads in (1, 2):
            torch.set_num_threads(threads)
            runs[threads] = [s for name in ds.sequences for s in final_scores(
                spec, open_sequence(ds.root, name, format=ds.format, frames=ds.frames_of(name)),
                max_range).values()]
        one, two = np.concatenate(runs[1]), np.concatenate(runs[2])
        margin = np.abs(two - 0.5)
        near = ", ".join(f"{d:g}: {int((margin < d).sum())}" for d in (1e-6, 1e-5, 1e-4, 1e-3))
        print(f"{spec}: {len(two)} points, {int((two > 0.5).sum())} predicted moving; "
              f"max |score(1 thread) - score(2 threads)| {np.abs(one - two).max():.2e}, "
              f"{int(((one > 0.5) != (two > 0.5)).sum())} labels flip; points within d of 0.5: {near}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or ["mos4d", "lmnet", "sceneflow"])
