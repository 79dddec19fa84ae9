#!/usr/bin/env python3
"""CI golden smoke check: run suites/ci-smoke-v1.toml on the tiny synthetic world, compare with the goldens.

    python .ci/smoke.py                                  # exit 1 and a diff table on a regression
    python .ci/smoke.py --update --reason "why"          # rewrite tests/golden/smoke.json, history kept

Tolerances are in the golden file (see mos4d_bench/report/golden.py), per method with the reason
(TOLERANCE below; --update writes them): the plain methods abs 1e-6 on IoU / precision / recall and
exact counts; sceneflow, mos4d and lmnet a little slack for float rounding on another CPU / BLAS.
About 40 s on an idle 2-core machine (mos4d's 16 steps are most of it; 146 s measured under load 7),
plus ~15 s to build the tiny world once (cached).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SUITE = REPO / "suites" / "ci-smoke-v1.toml"
GOLDEN = REPO / "tests" / "golden" / "smoke.json"
# Measured on this suite's scans by .ci/score_margins.py: the largest change of any final score
# between 1 and 2 torch threads (another summation order, as another CPU's kernels give) and how
# many of the ~495k points sit within 1e-4 of the 0.5 threshold, where such a change could flip them.
TOLERANCE = {
    "default": {"abs": 1e-6, "counts_rel": 0.0,
                "why": "integer counts of exact comparisons: nothing may vary"},
    "sceneflow": {"abs": 1e-4, "counts_rel": 1e-3,
                  "why": "KD-tree ties and per-cluster SVD fits may round differently on another CPU / BLAS"},
    "mos4d": {"abs": 1e-3, "counts_rel": 2e-3,
              "why": "float32 sparse convolutions sum in the order of the CPU's matmul kernels and threads: "
                     "scores moved by 0 between 1 and 2 threads here and no point lies within 1e-4 of 0.5 "
                     "(8 within 1e-3; 8 flips are 0.2 % of its smallest count, FP 4697)"},
    "lmnet": {"abs": 2e-3, "counts_rel": 1e-2,
              "why": "float32 2D convolutions (oneDNN picks kernels per CPU): scores moved by up to 1.8e-7 "
                     "between 1 and 2 threads here; 14 points lie within 1e-4 of 0.5 (134 within 1e-3), "
                     "and 14 flips are 1 % of its smallest count (TP 1382), 0.2 % of its precision"},
    # Only when the scans' data_sha256 differs from the golden's: the same code and seed gave other
    # bytes on another CPU (Embree's ray casts), so no value can be exact. The widest change seen
    # between two such machines: random p=0.05's TP 791 -> 779 (1.5 %: a point more or less in a scan
    # reshuffles its draws), IoUs by <= 4e-4. A changed default or a broken method moves far more.
    "other_data": {"abs": 3e-3, "counts_rel": 0.03,
                   "why": "the input scans differ from the goldens' (another CPU's ray casts), "
                          "so values may shift a little"},
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--suite", type=Path, default=SUITE)
    parser.add_argument("--golden", type=Path, default=GOLDEN)
    parser.add_argument("--out", type=Path, default=None, help="Suite output folder (default: a temporary one).")
    parser.add_argument("--update", action="store_true", help="Write the current values as the goldens.")
    parser.add_argument("--reason", default=None, help="Why the goldens change (required with --update).")
    parser.add_argument("--verbose", "-v", action="store_true",
                        help="Print every compared value, not only regressions.")
    args = parser.parse_args(argv)
    if args.update and not args.reason:
        parser.error("--update needs --reason (it goes into the golden file's history)")

    from mos4d_bench.provenance import git_commit
    from mos4d_bench.report import golden as g
    from mos4d_bench.sim.world import WORLD_VERSION
    from mos4d_bench.suites import expand_cells, load_suite, run_suite

    start = time.monotonic()
    suite = load_suite(args.suite)
    with tempfile.TemporaryDirectory(prefix="ci-smoke-") as scratch:
        out = args.out or Path(scratch)
        run_suite(suite, out, force=True)
        cells = g.cells_from_suite_dir(out)
        root = expand_cells(suite, out)[0].dataset.root
    data = g.data_sha256(root, suite.dataset.sequences, suite.dataset.frames)
    suite_path = args.suite.resolve()
    facts = {"suite": str(suite_path.relative_to(REPO)) if suite_path.is_relative_to(REPO) else str(args.suite),
             "suite_version": suite.version, "world_version": WORLD_VERSION, "data_sha256": data}

    if args.update:
        old = json.loads(args.golden.read_text()) if args.golden.is_file() else {}
        failed = [c for c, v in cells.items() if v.get("status") != "ok"]
        if failed:
            print(f"ci-smoke: not updating, cells failed: {failed}", file=sys.stderr)
            return 1
        history = old.get("history", []) + [{"date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                                             "commit": git_commit(REPO), "reason": args.reason}]
        golden = {**facts, "metrics": g.METRICS, "counts": g.COUNTS,
                  "tolerance": {**old.get("tolerance", {}), **TOLERANCE},
                  "cells": {c: {"method": v["method"], **{k: v[k] for k in g.METRICS + g.COUNTS}}
                            for c, v in sorted(cells.items())},
                  "history": history}
        args.golden.parent.mkdir(parents=True, exist_ok=True)
        args.golden.write_text(json.dumps(golden, indent=2) + "\n")
        print(f"ci-smoke: wrote {len(cells)} cells to {args.golden} ({time.monotonic() - start:.0f} s)")
        return 0

    golden = json.loads(args.golden.read_text())
    differences = g.compare(golden, cells, same_data=golden.get("data_sha256") == facts["data_sha256"])
    bad = g.regressions(differences)
    for key in ("suite_version", "world_version", "data_sha256"):
        if golden.get(key) != facts[key]:
            print(f"ci-smoke: note: {key} is {facts[key]!r}, the goldens were made with {golden.get(key)!r}"
                  + (" -- the input scans differ, so score changes may come from the data, not the scoring"
                     if key != "suite_version" else "")
                  + (", compared within the 'other_data' tolerances" if key == "data_sha256" else ""))
    if bad or args.verbose:
        print(g.diff_table(differences if args.verbose else bad))
    elapsed = time.monotonic() - start
    if bad:
        print(f"ci-smoke: {len(bad)} regression(s) against {args.golden} ({elapsed:.0f} s). If the change is intended: "
              f"python .ci/smoke.py --update --reason '...'", file=sys.stderr)
        return 1
    print(f"ci-smoke: {len(cells)} cells, {len(differences)} values within tolerance of {args.golden.name} "
          f"({elapsed:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
