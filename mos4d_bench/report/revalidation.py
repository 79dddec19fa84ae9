"""``leaderboard --revalidate``: probe every committed cell whose code alone moved, and write the tables again.

A cell whose probe gives the committed per-scan counts becomes current under the new fingerprint, its
figures kept and its ``revalidation`` column saying on how many scans, at which commit. A cell whose probe
differs stays in its table as ``stale`` with the first differing scan, and ``--check`` then asks for a
full run. The tables are written by the same code as a run's (:func:`~mos4d_bench.report.leaderboard.build`),
from the committed rows restored into a scratch folder, so nothing but the probes runs.
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from mos4d_bench.provenance import git_commit
from mos4d_bench.report.leaderboard import SCANS_SUFFIX, build, leaderboard_suites
from mos4d_bench.results import write_json
from mos4d_bench.suites import expand_cells, find_suite, load_suite
from mos4d_bench.suites.cells import ran_fingerprint
from mos4d_bench.suites.census import CENSUS_SUFFIX, census_current, suite_census
from mos4d_bench.suites.partial import restore_partial, revalidate_partial
from mos4d_bench.suites.restore import Committed, write_restored
from mos4d_bench.suites.revalidate import Outcome, probe_cell, verdict
from mos4d_bench.suites.spec import Suite


@dataclass
class Revalidation:
    """What one ``--revalidate`` did: the cells it made current, those that differ, and the cost."""

    current: list[str] = field(default_factory=list)
    differ: list[str] = field(default_factory=list)
    # committed sequences of unfinished cells (NAME.partial/), probed the same way
    sequences_current: list[str] = field(default_factory=list)
    sequences_differ: list[str] = field(default_factory=list)
    steps: int = 0  # scans the probes stepped
    scans: int = 0  # scans of the revalidated cells (what re-running them would step)
    cpu_s: float = 0.0  # method CPU time of the probes
    written: list[Path] = field(default_factory=list)


def _restore_suite(suite: Suite, runs: Path, committed: Committed, data: str | Path | None,
                   updates: dict[str, tuple[dict[str, Any], dict[str, Any]]]) -> None:
    """Every committed cell of ``suite`` as a folder in ``runs``: current rows as they are, ``updates``
    (fingerprint, figures) as revalidated, other finished rows with the fingerprint they ran under (stale)."""
    restore_partial(suite, runs, committed.table.parent, data)  # partial cells stay partial, none of it lost
    for cell in expand_cells(suite, runs, data, resolve=False):
        row = committed.rows.get(cell.id)
        if row is None:
            continue
        finished = row.get("status") in ("ok", "stale") and cell.id in committed.counts
        if cell.id in updates:
            fingerprint, figures = updates[cell.id]
            write_restored(replace(cell, fingerprint=fingerprint), committed, figures)
        elif finished:
            now = verdict(cell, row, committed.counts.get(cell.id), committed.units.get(cell.id)).action == "current"
            write_restored(cell if now else replace(cell, fingerprint=ran_fingerprint(row)), committed)
        elif row.get("status") == "failed":
            write_json(cell.folder / "error.json", {"status": "failed", "error": row.get("error"),
                                                    "cell": cell.to_dict()})


def _tally(result: Revalidation, name: str, outcome: Outcome, echo: Callable[[str], None], rerun: str,
           sequence: bool = False) -> None:
    """Count one probe into ``result`` (a cell's, or a committed ``sequence``'s) and say what it found
    (``rerun``: the flags of the full run it needs)."""
    result.steps, result.scans, result.cpu_s = (result.steps + outcome.steps, result.scans + outcome.of,
                                                result.cpu_s + outcome.cpu_s)
    current, differ = (result.sequences_current, result.sequences_differ) if sequence else (result.current,
                                                                                            result.differ)
    if outcome.ok:
        current.append(name)
        echo(f"{name}: revalidated on {outcome.scans} of {outcome.of} scans ({outcome.online_scans} online), "
             f"{outcome.steps} steps: identical counts")
    else:
        differ.append(name)
        echo(f"{name}: differs, needs a full run ({outcome.first_difference}): mos4d-bench leaderboard {rerun}")


def revalidate(suites: list[str] | None = None, out: str | Path = "leaderboard", work: str | Path = "runs/revalidate",
               data: str | Path | None = None, suites_folder: str | Path | None = None,
               readme: str | Path | Sequence[str | Path] | None = None,
               echo: Callable[[str], None] = print) -> Revalidation:
    """Probe the cells of the chosen suites (default: the default leaderboard's) whose code alone moved, and
    the committed sequences of their unfinished cells; count again a label census that other code counted;
    write the tables of the suites where something was probed or counted. Probes are kept in ``work``
    (resumable)."""
    out, work = Path(out), Path(work)
    folder = Path(suites_folder) if suites_folder else None
    defaults = leaderboard_suites(folder)
    chosen = {s.stem: s for s in (load_suite(find_suite(n, folder)) for n in (suites or defaults))}
    commit = git_commit()
    result = Revalidation()
    updates: dict[str, dict[str, tuple[dict[str, Any], dict[str, Any]]]] = {}
    for stem, suite in chosen.items():
        for cell_id, sequence, outcome in revalidate_partial(suite, work / stem, out, data, work / stem, commit):
            _tally(result, f"{stem}/{cell_id} sequence {sequence}", outcome, echo,
                   f"--only-stale --suites {stem} --cells {cell_id} --sequences {sequence}", sequence=True)
            updates.setdefault(stem, {})  # its table shows the sequences it holds
        committed = Committed.read(out / f"{stem}.csv", out / f"{stem}{SCANS_SUFFIX}")
        todo = [c for c in expand_cells(suite, work / stem, data, resolve=False)
                if verdict(c, committed.rows.get(c.id), committed.counts.get(c.id),
                           committed.units.get(c.id)).action == "revalidate"]
        if not todo:
            continue
        by_id = {c.id: c for c in expand_cells(suite, work / stem, data)}  # builds a synthetic world if needed
        for listed in todo:
            cell = by_id[listed.id]
            outcome = probe_cell(cell, committed.counts[cell.id], work / stem)
            record = outcome.record(cell.fingerprint["code"], commit)
            figures = {**committed.figures(cell.id), "revalidation": json.dumps(record, sort_keys=True)}
            _tally(result, f"{stem}/{cell.id}", outcome, echo, f"--only-stale --suites {stem}")
            if outcome.ok:
                figures.update(outcome.pose_columns or {})
                updates.setdefault(stem, {})[cell.id] = (cell.fingerprint, figures)
            else:
                updates.setdefault(stem, {})[cell.id] = (ran_fingerprint(committed.rows[cell.id]), figures)
    for stem, suite in chosen.items():  # a census counted by other code: counted again, as --only-stale would
        census = out / f"{stem}{CENSUS_SUFFIX}"
        if (out / f"{stem}.csv").is_file() and census_current(suite, census) is not None \
                and suite_census(suite, census, data, on_note=echo) is not None:
            updates.setdefault(stem, {})
    if not updates:
        return result
    with tempfile.TemporaryDirectory(prefix="mos4d-bench-revalidate-") as scratch:
        runs = Path(scratch)
        shown = {Path(p).stem: load_suite(p) for p in defaults} | chosen  # compared suites are read from here too
        for stem, suite in shown.items():
            committed = Committed.read(out / f"{stem}.csv", out / f"{stem}{SCANS_SUFFIX}")
            _restore_suite(suite, runs / stem, committed, data, updates.get(stem, {}))
        result.written = build([chosen[s].path for s in updates], out=out, runs=runs, run=False, data=data,
                               suites_folder=suites_folder, readme=readme, on_note=echo)
    return result
