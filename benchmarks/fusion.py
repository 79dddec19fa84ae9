"""Binary Bayes filter fusion per step next to a straightforward numpy log-odds update.

Each step the N scans of the window (M points each) get one more prediction. Timed
alternately, on the same logits:

- ours: ``BayesFilter.update`` for every scan of the window, given the network's moving
  logits (one in-place add per scan; the prior's term is taken off when a belief is read);
- naive: the update as the paper writes it, per point from the predicted probability,
  ``l[s] = l[s] + log(p / (1 - p)) - logit(p0)`` (how a pipeline that keeps softmax
  probabilities computes it);
- naive from logits: ``l[s] = l[s] + logit(xi) - logit(p0)`` given the same logits as ours
  (no ``log`` per point: the stricter reference; both are memory-bound adds, ours does one
  pass over three arrays, this one two passes and two fresh arrays);
- for context, each update followed by turning every belief back into a probability (the
  revisions the method returns).

The last line is ``ratio_vs_naive=<r> ratio_vs_naive_logits=<r2> fuse_ms=<ours> ...``: ``r``
the median per-step ratio of our update over the naive one (goal <= 0.5), ``r2`` over the
stricter reference.

    python benchmarks/fusion.py [--scans 10] [--points 120000] [--steps 200]
"""

import argparse
import statistics
import time

import numpy as np
from _common import describe, finish, header, paired_ratio, parse

from mos4d_bench.methods.mos4d.fusion import BayesFilter, logit, sigmoid


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=10)
    parser.add_argument("--points", type=int, default=120_000)
    parser.add_argument("--steps", type=int, default=200)
    args = parse(parser, quick={"scans": 3, "points": 5000, "steps": 5})
    header()
    rng = np.random.default_rng(0)
    logits = [rng.normal(size=args.points).astype(np.float32) for _ in range(args.scans)]
    probs = [sigmoid(x) for x in logits]
    l0 = np.float32(logit(0.25))
    bayes = BayesFilter(prior=0.25)
    naive: dict[int, np.ndarray] = {}
    times: dict[str, list[float]] = {"ours": [], "naive_logit": [], "naive": [], "ours_prob": [], "naive_prob": []}
    for step in range(args.steps):
        window = range(step, step + args.scans)
        for scan in window:
            naive.setdefault(scan, np.zeros(args.points, np.float32))
        t0 = time.perf_counter()
        for k, scan in enumerate(window):
            bayes.update(scan, logits[k])
        t1 = time.perf_counter()
        for k, scan in enumerate(window):
            naive[scan] = naive[scan] + logits[k] - l0
        t2 = time.perf_counter()
        for k, scan in enumerate(window):
            naive[scan] = naive[scan] + np.log(probs[k] / (1 - probs[k])) - l0
        t3 = time.perf_counter()
        for scan in window:
            bayes.probability(scan)
        t4 = time.perf_counter()
        for scan in window:
            1.0 / (1.0 + np.exp(-naive[scan]))
        t5 = time.perf_counter()
        bayes.drop(step)
        naive.pop(step)
        for key, dt in zip(times, (t1 - t0, t2 - t1, t3 - t2, t1 - t0 + t4 - t3, t2 - t1 + t5 - t4)):
            times[key].append(dt)
    # the filter's fused state is the paper's log-odds sum (after the first N steps every scan of a window is full)
    np.testing.assert_allclose(bayes.beliefs[args.steps].log_odds[:10],
                               sum(logits[k][:10] - l0 for k in range(1, args.scans)), rtol=1e-4, atol=1e-4)
    print(f"{args.scans} scans x {args.points} points, {args.steps} steps")
    print(describe("ours: BayesFilter.update of the window", times["ours"]))
    print(describe("naive from logits: l = l + logit - l0 per scan", times["naive_logit"]))
    print(describe("naive: l = l + log(p / (1 - p)) - l0 per scan", times["naive"]))
    print(describe("ours + probabilities of every belief", times["ours_prob"]))
    print(describe("naive from logits + probabilities of every belief", times["naive_prob"]))
    med = {k: statistics.median(v) * 1e3 for k, v in times.items()}
    finish(ratio_vs_naive=paired_ratio(times["ours"], times["naive"]),
           ratio_vs_naive_logits=paired_ratio(times["ours"], times["naive_logit"]),
           ratio_with_prob_vs_logits=paired_ratio(times["ours_prob"], times["naive_prob"]),
           fuse_ms=med["ours"], naive_ms=med["naive"], naive_logits_ms=med["naive_logit"],
           fuse_and_prob_ms=med["ours_prob"])


if __name__ == "__main__":
    main()
