"""How many test sequences a table needs for its intervals: the half-width against the number of sequences.

Issue 16 asks for a main table whose 95 % half-widths are at most 0.02 IoU_MOS; Table I's four test
sequences (800 scans) give 0.04-0.06. This script says how many sequences it takes. It simulates
sequences 11, 12, ... of the default world
(seed 0, ``--scans`` scans each, the default preset's test-sequence length), runs one method on each
(default ``sceneflow``: on 11-14 the widest interval of Table I, and the cheapest learned-free
row), scores 0-50 m, and prints the block-bootstrap half-width of its final IoU_MOS after the first
k sequences, exactly as the leaderboard computes it (:mod:`mos4d_bench.scoring.bootstrap`). Each
sequence is simulated into a temporary folder and removed once scored; ``--jobs`` run in parallel.

    python benchmarks/split_size.py [--method sceneflow] [--count 60] [--jobs 2] [--target 0.02]
    python benchmarks/split_size.py --count 3 --scans 60 --azimuth 512      # a quick look
    python benchmarks/split_size.py --cell runs/leaderboard/synthetic-benchmark-large-v1/sceneflow
                                    # the counts a suite's cell already has (seq_XX/per_scan.csv), in its order

Sequences 11-14 are the default preset's test split, scan for scan (a sequence depends only on its
id, length and seed), so k = 4 reproduces Table I's sceneflow row.

Last line: ``sequences_needed=`` the smallest k from which the half-width stays at most
``--target`` up to ``--count`` (``none`` when the last is above it; the width wobbles as sequences
are added, so the first k below the target, ``first_below=``, can be too few), ``halfwidth_at=``
the half-width at ``--at`` sequences (when ``--count`` reaches it), ``halfwidth_last=``.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pandas as pd
from _common import parse

from mos4d_bench.datasets.synthetic import PRESETS


def score_sequence(args: tuple[str, str, int, int | None]) -> pd.DataFrame:
    """One simulated sequence's per-scan counts (sequence, scan_index, tp_final, union_final)."""
    import torch

    from mos4d_bench.datasets import open_sequence
    from mos4d_bench.runner import run
    from mos4d_bench.sim import simulate
    from mos4d_bench.suites.intervals import scan_counts

    torch.set_num_threads(1)
    method, sequence, scans, azimuth = args
    folder = Path(tempfile.mkdtemp(prefix=f"split-size-{sequence}-"))
    try:
        simulate(folder / "data", domain="urban", sensor="hdl64", sequences=[sequence], n_scans=scans, seed=0,
                 azimuth=azimuth, progress=False)
        run(method, open_sequence(folder / "data", sequence, format="synthetic"), out=folder / f"seq_{sequence}",
            min_range=0.0, max_range=50.0)
        return scan_counts(folder, [sequence])
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def half_width(frame: pd.DataFrame, sequences: list[str]) -> tuple[float, float]:
    from mos4d_bench.scoring.bootstrap import interval, resample_weights

    rows = frame[frame["sequence"].isin(sequences)]
    weights = resample_weights([int((rows["sequence"] == s).sum()) for s in sequences])
    point, lo, hi = interval(rows["tp_final"].to_numpy(), rows["union_final"].to_numpy(), weights)
    return point, (hi - lo) / 2


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--method", default="sceneflow")
    parser.add_argument("--first", type=int, default=11, help="First sequence id.")
    parser.add_argument("--count", type=int, default=60, help="How many sequences.")
    parser.add_argument("--scans", type=int, default=PRESETS["default"]["test_scans"],
                        help="Scans per sequence (default: the default preset's test-sequence length).")
    parser.add_argument("--azimuth", type=int, default=None, help="Azimuth steps (default: the sensor's 2048).")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--target", type=float, default=0.02)
    parser.add_argument("--at", type=int, default=48, help="Also print the half-width at this many sequences.")
    parser.add_argument("--cell", type=Path, default=None,
                        help="A finished suite cell folder: read its sequences' per-scan counts, simulate nothing.")
    args = parse(parser, quick={"count": 2, "scans": 20, "azimuth": 256, "at": 2, "jobs": 1})

    if args.cell is not None:
        from mos4d_bench.results import read_json
        from mos4d_bench.suites.intervals import scan_counts

        sequences = [str(s) for s in read_json(args.cell / "summary.json")["sequences"]]
        frame = scan_counts(args.cell, sequences)
        args.method = read_json(args.cell / "summary.json")["method"]["name"]
        args.scans = len(frame) // len(sequences)
    else:
        sequences = [f"{i:02d}" for i in range(args.first, args.first + args.count)]
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            frame = pd.concat(pool.map(score_sequence, [(args.method, s, args.scans, args.azimuth)
                                                        for s in sequences]), ignore_index=True)
    first, needed, at_k = None, None, None
    print(f"{args.method}: final IoU_MOS and its 95 % half-width over the first k sequences ({args.scans} scans each)")
    for k in range(1, len(sequences) + 1):
        point, width = half_width(frame, sequences[:k])
        below = width <= args.target
        first = k if first is None and below else first
        needed = (needed or k) if below else None
        at_k = width if k == args.at else at_k
        print(f"  k={k:3d} scans={k * args.scans:6d} iou={point:.4f} half_width={width:.4f}")
    print(f"sequences_needed={needed if needed is not None else 'none'} "
          f"first_below={first if first is not None else 'none'} "
          f"halfwidth_at={'n/a' if at_k is None else f'{at_k:.4f}'} "
          f"at_sequences={args.at} halfwidth_last={width:.4f} target={args.target:g} method={args.method}")


if __name__ == "__main__":
    main()
