"""What the default leaderboard costs: a full re-run against a revalidation, from the committed tables.

A full re-run steps every scan of every cell: its method time is each row's own measurement,
``cpu_ms_mean`` x ``n_scans`` (the CPU time of the cell's steps, memoised network outputs shared by
cells that differ after the network included, as they ran). A revalidation
(``leaderboard --revalidate``) steps only its probes: each revalidated row's ``revalidation`` record
keeps the scans its probe stepped and their CPU time. Both are printed per suite, in core-hours, and
the headline is their ratio (the goal: at most a tenth). Data simulation is left out of both: a world
is built once per machine and cached.

    python benchmarks/leaderboard_cost.py [--out leaderboard] [--quick]

``--quick`` reads the first suite only. Last line: ``revalidate_vs_rerun=`` (method time),
``steps_ratio=`` (scans the probes stepped over the revalidated cells' scans), ``rerun_core_h=``,
``revalidate_core_h=``, ``revalidated_cells=``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pandas as pd

from mos4d_bench.report.leaderboard import leaderboard_suites


def suite_cost(table: Path) -> dict[str, float]:
    board = pd.read_csv(table)
    ok = board[board["status"] == "ok"]
    rerun_s = float((pd.to_numeric(ok["cpu_ms_mean"], errors="coerce").fillna(0.0) * ok["n_scans"]).sum()) / 1e3
    records = [json.loads(r) for r in ok.get("revalidation", pd.Series(dtype=object)).dropna()]
    records = [r for r in records if r.get("ok") and "cpu_s" in r]
    return {"cells": len(ok), "scans": float(sum(r["of"] for r in records)), "rerun_s": rerun_s,
            "revalidated": len(records),
            "probe_steps": float(sum(r["steps"] for r in records)), "probe_s": float(sum(r["cpu_s"] for r in records))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("leaderboard"), help="the committed leaderboard folder")
    parser.add_argument("--quick", action="store_true", help="the first suite only")
    args = parser.parse_args()
    stems = [Path(p).stem for p in leaderboard_suites()]
    if args.quick:
        stems = stems[:1]
    total = {"cells": 0, "scans": 0.0, "rerun_s": 0.0, "revalidated": 0, "probe_steps": 0.0, "probe_s": 0.0}
    print(f"{'suite':32s} {'cells':>5s} {'re-run core-h':>13s} {'revalidated':>11s} {'probe core-h':>12s}")
    for stem in stems:
        cost = suite_cost(args.out / f"{stem}.csv")
        for key in total:
            total[key] += cost[key]
        print(f"{stem:32s} {cost['cells']:5d} {cost['rerun_s'] / 3600:13.3f} {cost['revalidated']:11d} "
              f"{cost['probe_s'] / 3600:12.3f}")
    ratio = total["probe_s"] / total["rerun_s"] if total["rerun_s"] else float("nan")
    steps = total["probe_steps"] / total["scans"] if total["scans"] else float("nan")
    print(f"revalidate_vs_rerun={ratio:.4f} steps_ratio={steps:.4f} rerun_core_h={total['rerun_s'] / 3600:.3f} "
          f"revalidate_core_h={total['probe_s'] / 3600:.3f} revalidated_cells={total['revalidated']} "
          f"cells={total['cells']}")


if __name__ == "__main__":
    main()
