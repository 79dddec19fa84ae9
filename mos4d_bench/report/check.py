"""``leaderboard --check``: which committed cells are not current, and what makes each current, cheaply
(nothing runs, nothing is built).

A cell whose code alone moved can be revalidated (:mod:`mos4d_bench.suites.revalidate`: a probe of its
scans, minutes); one whose weights, parameters or scans changed, or whose revalidation failed, must run
again (``--only-stale`` runs just those).
"""

from __future__ import annotations

from pathlib import Path

from mos4d_bench.report.leaderboard import SCANS_SUFFIX, leaderboard_suites
from mos4d_bench.suites import expand_cells, find_suite, load_suite
from mos4d_bench.suites.census import CENSUS_SUFFIX, census_current
from mos4d_bench.suites.restore import Committed
from mos4d_bench.suites.revalidate import verdict

FIXES = {"revalidate": "mos4d-bench leaderboard --revalidate --suites {suite}",
         "re-run": "mos4d-bench leaderboard --only-stale --suites {suite}",
         "run": "mos4d-bench leaderboard --only-stale --suites {suite}"}


def check(out: str | Path = "leaderboard", suites: list[str] | None = None,
          suites_folder: str | Path | None = None) -> list[str]:
    """One line per committed cell of the tables in ``out`` that is not current (empty when all are).

    Every cell the suite has now must be in its ``NAME.csv`` with the fingerprint the current code and
    weights give it, or be marked ``needs training`` while its models still have no weights. Each line
    says what the cell needs (``revalidate``, ``re-run``, ``run``), why, and the command that does it.
    """
    out = Path(out)
    folder = Path(suites_folder) if suites_folder else None
    problems = []
    for name in suites or leaderboard_suites(folder):
        suite = load_suite(find_suite(name, folder))
        stem = suite.stem
        table = out / f"{stem}.csv"
        if not table.is_file():
            problems.append(f"{stem}: no committed table {table}")
            continue
        committed = Committed.read(table, out / f"{stem}{SCANS_SUFFIX}")
        stale_census = census_current(suite, out / f"{stem}{CENSUS_SUFFIX}")
        if stale_census and committed.counts:
            problems.append(f"{stem}: recount ({stale_census}; nothing runs but the label count): "
                            f"{FIXES['run'].format(suite=stem)}")
        for cell in expand_cells(suite, out / ".check", resolve=False):
            row = committed.rows.get(cell.id)
            found = verdict(cell, row, committed.counts.get(cell.id), committed.units.get(cell.id))
            if found.action == "current":
                continue
            commit = row.get("commit") if row and isinstance(row.get("commit"), str) else None
            ran = f"; ran at commit {commit}" if commit else ""
            fix = FIXES.get(found.action)
            problems.append(f"{stem}/{cell.id}: {found.action} ({found.reason}{ran})"
                            + (f": {fix.format(suite=stem)}" if fix else ""))
    return problems
