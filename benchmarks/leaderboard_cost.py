"""What the default leaderboard costs: a full re-run against a revalidation, from the committed tables.

A full re-run steps every scan of every cell: its method time is each row's own measurement,
``cpu_ms_mean`` x ``n_scans`` (the CPU time of the cell's steps, memoised network outputs shared by
cells that differ after the network included, as they ran). A revalidation
(``leaderboard --revalidate``) steps only its probes: each revalidated row's ``revalidation`` record
keeps the scans its probe stepped and their CPU time. Both are printed per suite, in core-hours, and
the headline is their ratio (the goal: at most a tenth). A revalidated row ran its probes with the
code that is current now, so ``now_core_h`` prices a full re-run at today's speed: the probes' CPU
time per step times the row's scans (a row that was re-run, not revalidated, is priced by its own
``cpu_ms_mean``). Data simulation is left out of all three: a world is built once per machine and
cached.

    python benchmarks/leaderboard_cost.py [--out leaderboard] [--quick] [--suites A,B] [--without METHOD]

``--quick`` reads the first suite only; ``--suites`` some suites only; ``--without`` leaves a method's
rows out (repeatable), so that a leaderboard that has grown since a figure was measured can be
priced on that figure's cells. Last line: ``revalidate_vs_rerun=`` (method time),
``steps_ratio=`` (scans the probes stepped over the revalidated cells' scans), ``rerun_core_h=``,
``revalidate_core_h=``, ``now_core_h=`` (a full re-run at the speed of the current code),
``revalidated_cells=``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pandas as pd

from mos4d_bench.report.leaderboard import leaderboard_suites


def suite_cost(table: Path, without: tuple[str, ...] = ()) -> dict[str, float]:
    board = pd.read_csv(table)
    ok = board[(board["status"] == "ok") & ~board["method"].isin(without)]
    own_s = pd.to_numeric(ok["cpu_ms_mean"], errors="coerce").fillna(0.0) * ok["n_scans"] / 1e3
    rerun_s = float(own_s.sum())
    records = []
    now_s = 0.0
    for raw, own, scans in zip(ok.get("revalidation", pd.Series([None] * len(ok), index=ok.index)), own_s,
                               ok["n_scans"], strict=True):
        record = json.loads(raw) if isinstance(raw, str) else None
        if record and record.get("ok") and "cpu_s" in record and record.get("steps"):
            records.append(record)
            now_s += record["cpu_s"] / record["steps"] * float(scans)
        else:
            now_s += float(own)
    return {"cells": len(ok), "scans": float(sum(r["of"] for r in records)), "rerun_s": rerun_s, "now_s": now_s,
            "revalidated": len(records),
            "probe_steps": float(sum(r["steps"] for r in records)), "probe_s": float(sum(r["cpu_s"] for r in records))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("leaderboard"), help="the committed leaderboard folder")
    parser.add_argument("--quick", action="store_true", help="the first suite only")
    parser.add_argument("--suites", help="comma-separated suite stems (default: the default leaderboard's)")
    parser.add_argument("--without", action="append", default=[], metavar="METHOD",
                        help="leave this method's rows out (repeatable)")
    args = parser.parse_args()
    stems = [Path(p).stem for p in leaderboard_suites()]
    if args.suites:
        wanted = [s.strip() for s in args.suites.split(",") if s.strip()]
        unknown = sorted(set(wanted) - set(stems))
        if unknown:
            parser.error(f"not on the default leaderboard: {', '.join(unknown)}")
        stems = [s for s in stems if s in wanted]
    if args.quick:
        stems = stems[:1]
    total = {"cells": 0, "scans": 0.0, "rerun_s": 0.0, "now_s": 0.0, "revalidated": 0, "probe_steps": 0.0,
             "probe_s": 0.0}
    print(f"{'suite':32s} {'cells':>5s} {'re-run core-h':>13s} {'now core-h':>10s} {'revalidated':>11s} "
          f"{'probe core-h':>12s}")
    for stem in stems:
        cost = suite_cost(args.out / f"{stem}.csv", tuple(args.without))
        for key in total:
            total[key] += cost[key]
        print(f"{stem:32s} {cost['cells']:5d} {cost['rerun_s'] / 3600:13.3f} {cost['now_s'] / 3600:10.3f} "
              f"{cost['revalidated']:11d} {cost['probe_s'] / 3600:12.3f}")
    ratio = total["probe_s"] / total["rerun_s"] if total["rerun_s"] else float("nan")
    steps = total["probe_steps"] / total["scans"] if total["scans"] else float("nan")
    print(f"revalidate_vs_rerun={ratio:.4f} steps_ratio={steps:.4f} rerun_core_h={total['rerun_s'] / 3600:.3f} "
          f"revalidate_core_h={total['probe_s'] / 3600:.3f} now_core_h={total['now_s'] / 3600:.3f} "
          f"revalidated_cells={total['revalidated']} "
          f"cells={total['cells']}")


if __name__ == "__main__":
    main()
