"""Revalidation by behaviour: a committed cell whose code moved, but whose weights, parameters and scans did
not, is run again on a probe of its scans; identical per-scan counts make its row current under the new code.

A table's row is current while the fingerprint of the code and inputs it ran with is today's
(:mod:`mos4d_bench.suites.identity`). When only the code part moved, re-running every cell is not
needed to know whether the numbers moved: the probe replays, in every sequence of the cell, its first
:data:`FIXED` scans, and :data:`CHOSEN` scans of one block that the new fingerprint picks (so successive
changes look at different scans), and compares each scan's counts (TP, FP, FN final and online, and
its point count where the table kept them) with ``NAME.scans.csv.gz``. No tolerance: one flipped point
means a full run. A block starts where :meth:`~mos4d_bench.method.Method.replay_from` says a fresh
replay reproduces it (its :attr:`~mos4d_bench.method.Method.context` earlier, or the sequence's start),
and runs the method's ``horizon`` past its last scan, so its final counts are the whole run's; it reads
a slice of the whole opened sequence (:class:`~mos4d_bench.datasets.base.SequenceSlice`), so odometry
estimated over the whole sequence is the same.

:func:`verdict` is what ``leaderboard --check`` says of each committed cell; :func:`revalidate_cell`
runs one probe.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from mos4d_bench.results import read_json, write_json
from mos4d_bench.suites.cells import PARTIAL, ran_fingerprint
from mos4d_bench.suites.files import slug
from mos4d_bench.suites.identity import method_params, same_config
from mos4d_bench.suites.intervals import COUNT_COLUMNS, EXACT_COLUMNS, counts_of
from mos4d_bench.suites.maps import same_units
from mos4d_bench.suites.models import missing_models
from mos4d_bench.suites.restore import comparable
from mos4d_bench.suites.spec import Cell

FIXED = 5  # scored scans at the start of every sequence
CHOSEN = 5  # scored scans of the one block the new fingerprint chooses
COMPARED = [c for c in (*COUNT_COLUMNS, *EXACT_COLUMNS) if c not in ("sequence", "scan_index")]
ONLINE = [c for c in COMPARED if c.endswith("_online") or c == "n_points"]


@dataclass(frozen=True)
class Verdict:
    """What a committed cell needs: ``current``, ``revalidate`` (its code alone moved), ``re-run`` (its
    weights, parameters or scans changed, a revalidation failed, or the row cannot say), ``run`` (not in
    the table), ``train`` (its models have no weights yet, as the row says), ``failed``."""

    action: str
    reason: str = ""


def _json(text: Any) -> Any:
    try:
        return json.loads(text) if isinstance(text, str) and text else None
    except ValueError:
        return None


def same_scans(cell: Cell, counts: pd.DataFrame | None, n_scans: Any) -> bool:
    """The committed counts cover the cell's sequences, in order, with the row's number of scans."""
    if counts is None:
        return False
    try:
        return (list(dict.fromkeys(counts["sequence"])) == list(cell.sequences)
                and len(counts) == int(float(n_scans)))
    except (TypeError, ValueError):
        return False


def moved_beyond_code(then: dict[str, Any], params: Any, last: Any, cell: Cell) -> str | None:
    """Why a run made under fingerprint ``then`` with ``params`` (``last``: the record of its latest probe)
    cannot be revalidated by probe under ``cell``'s current fingerprint; None when its code alone moved.
    Shared by committed rows (:func:`verdict`) and committed sequences of unfinished cells (``partial``)."""
    now = cell.fingerprint
    if then.get("maps") != now.get("maps"):  # the map evaluation: a probe of per-scan counts cannot check it
        return "its map evaluation (code or [maps] settings) changed"
    if any((then.get(k) or []) != (now.get(k) or []) for k in ("weights", "folders")):
        return "its weights or input folders changed"
    if comparable(params or {}) != comparable(cell.params):
        return "its parameters changed"
    last = last if isinstance(last, dict) else {}
    if last.get("ok") is False and last.get("code") == now["code"]:
        return f"its revalidation failed: {last.get('first_difference')}"
    return None


def probe_cell(cell: Cell, counts: pd.DataFrame, work: str | Path) -> Outcome:
    """:func:`revalidate_cell`, with a probe that cannot run (an error of the method or its data) as a failed
    one: it tells nothing, so what it probed runs again in full."""
    try:
        return revalidate_cell(cell, counts, work)
    except Exception as exc:  # noqa: BLE001 - any failure means "not shown identical"
        return Outcome(False, 0, 0, len(counts), 0, 0.0, f"the probe failed: {type(exc).__name__}: {exc}")


def verdict(cell: Cell, row: dict[str, Any] | None, counts: pd.DataFrame | None,
            units: pd.DataFrame | None = None) -> Verdict:
    """What the committed ``row`` (and its per-scan ``counts``, a map-scored cell's ``units``) of ``cell``
    needs under the current code."""
    if row is None:
        return Verdict("run", "not in the table")
    status = row.get("status")
    if status == "needs training":
        return Verdict("run", "its models have weights now") if not missing_models(cell) else Verdict("current")
    if str(status).startswith(PARTIAL):
        return Verdict("run", f"{status} finished: the others still to run")
    if status == "not run":
        return Verdict("run", "not run yet")
    if status not in ("ok", "stale"):
        return Verdict("failed", f"{status} ({row.get('error')})")
    now = cell.fingerprint
    if cell.maps is not None and status == "ok" and not same_units(cell, units):
        return Verdict("re-run", "the table has no map units for it (NAME.maps.csv.gz)")
    if status == "ok" and str(row.get("ran_fingerprint")) == now["sha256"]:
        return Verdict("current")
    then = ran_fingerprint(row)
    if "code" not in then:
        return Verdict("re-run", "the row does not record which part of its fingerprint it ran with")
    moved = moved_beyond_code(then, _json(row.get("params")), _json(row.get("revalidation")), cell)
    if moved:
        return Verdict("re-run", moved)
    if not same_scans(cell, counts, row.get("n_scans")):
        return Verdict("re-run", "its scans changed (or the table has no per-scan counts for it)")
    if then["code"] == now["code"]:  # e.g. a stale row whose run predates its code's last change
        return Verdict("re-run", "the row is stale under the code it records")
    return Verdict("revalidate", "its code changed, its weights, parameters and scans did not")


@dataclass(frozen=True)
class Block:
    """One replay of a probe: positions ``start:end`` of a sequence, compared from ``first`` on (final
    counts up to ``stop``, or to the end when the replay reaches the sequence's end)."""

    sequence: str
    start: int
    first: int
    stop: int
    end: int
    length: int

    @property
    def final_stop(self) -> int:
        return self.length if self.end == self.length else self.stop


def plan(lengths: dict[str, int], method: Any, key: str) -> list[Block]:
    """The probe's replays: each sequence's first :data:`FIXED` scans, and :data:`CHOSEN` scans at a place
    ``key`` (the new fingerprint) picks among all sequences, each run ``method.horizon`` scans on."""
    def block(name: str, first: int, stop: int) -> Block:
        n = lengths[name]
        return Block(name, method.replay_from(first), first, stop, min(n, stop + int(method.horizon)), n)

    blocks = {name: block(name, 0, min(FIXED, n)) for name, n in lengths.items()}
    chosen = [name for name, n in lengths.items() if n >= FIXED + CHOSEN]
    if not chosen:
        return list(blocks.values())
    digest = int(hashlib.sha256(key.encode()).hexdigest(), 16)
    name = chosen[digest % len(chosen)]
    first = FIXED + (digest // len(chosen)) % (lengths[name] - FIXED - CHOSEN + 1)
    extra = block(name, first, first + CHOSEN)
    if extra.start <= blocks[name].end:  # the replays would overlap: one from the start covers both
        blocks[name] = block(name, 0, extra.stop)
        return list(blocks.values())
    return [*blocks.values(), extra]


@dataclass
class Outcome:
    """A probe's result: identical counts on every compared scan, or the first scan that differs."""

    ok: bool
    scans: int  # scans whose final and online counts were compared
    online_scans: int  # scans whose online counts were compared (the final ones and the replays' tails)
    of: int  # the cell's scans
    steps: int  # scans the probe's replays stepped (its cost, beside the cell's `of`)
    cpu_s: float  # the method's CPU time over those steps
    first_difference: str | None = None
    pose_columns: dict[str, Any] | None = None

    def record(self, code: str, commit: str) -> dict[str, Any]:
        """The row's ``revalidation`` column."""
        short = commit[:10] + ("-dirty" if commit.endswith("-dirty") else "")
        return {"ok": self.ok, "code": code, "commit": short, "scans": self.scans,
                "online_scans": self.online_scans, "of": self.of, "steps": self.steps, "cpu_s": round(self.cpu_s, 1),
                **({"first_difference": self.first_difference} if self.first_difference else {})}


def _difference(block: Block, committed: pd.DataFrame, probe: pd.DataFrame) -> tuple[str | None, int, int]:
    """The first compared scan whose counts differ (or None), and how many scans were compared in each mode."""
    rows = committed.reset_index(drop=True)
    final_n = online_n = 0
    for i, now in enumerate(probe.itertuples(index=False)):
        position = block.start + i
        if position < block.first:
            continue
        then = rows.iloc[position]
        if int(then["scan_index"]) != int(now.scan_index):
            return (f"sequence {block.sequence} position {position}: scan {now.scan_index}, the table has "
                    f"scan {then['scan_index']}"), final_n, online_n
        columns = COMPARED if position < block.final_stop else ONLINE
        for col in columns:
            if col not in rows or pd.isna(then[col]):  # a table written before it kept this column
                continue
            value = getattr(now, col)
            if int(then[col]) != int(value):
                return (f"sequence {block.sequence} scan {now.scan_index}: {col} {int(then[col])} in the table, "
                        f"{int(value)} now"), final_n, online_n
        final_n += position < block.final_stop
        online_n += 1
    return None, final_n, online_n


def revalidate_cell(cell: Cell, counts: pd.DataFrame, work: str | Path) -> Outcome:
    """Run the probe of ``cell`` (its current config and fingerprint) against its committed ``counts``.

    Replays are written under ``work/CELL/code-CODE/`` and reused when run again (resumable).
    """
    from mos4d_bench.datasets import open_sequence
    from mos4d_bench.datasets.poses import pose_columns
    from mos4d_bench.method import make_method
    from mos4d_bench.runner import run

    ds, ev = cell.dataset, cell.evaluation
    method = make_method(cell.method, **method_params(cell))
    committed = {name: frame.reset_index(drop=True) for name, frame in counts.groupby("sequence", sort=False)}
    opened = {}
    for name in ds.sequences:
        opened[name] = open_sequence(ds.root, name, format=ds.format, frames=ds.frames_of(name),
                                     poses=ds.poses or "file", **ds.options)
        if len(opened[name]) != len(committed.get(name, ())):
            return Outcome(False, 0, 0, len(counts), 0, 0.0, f"sequence {name} has {len(opened[name])} scans, "
                           f"the table {len(committed.get(name, ()))}")
    blocks = plan({n: len(s) for n, s in opened.items()}, method, cell.fingerprint["sha256"])
    root = Path(work) / slug(cell.id) / f"code-{cell.fingerprint['code']}"
    final_n = online_n = steps = 0
    cpu_s = 0.0
    for block in blocks:
        folder = root / f"seq_{slug(block.sequence)}_{block.start}-{block.end}"
        marker = folder / "probe.json"
        reuse = marker.is_file() and same_config(read_json(marker).get("cell", {}), cell.to_dict())
        summary = read_json(folder / "summary.json") if reuse else run(
            method, opened[block.sequence].slice(block.start, block.end), out=folder, min_range=ev.min_range,
            max_range=float("inf") if ev.max_range is None else ev.max_range, seed=cell.seed)
        if not reuse:
            write_json(marker, {"cell": cell.to_dict(), "block": asdict(block)})
        probe = counts_of(pd.read_csv(folder / "per_scan.csv"), block.sequence)
        difference, f, o = _difference(block, committed[block.sequence], probe)
        steps += block.end - block.start
        cpu_s += (summary.get("cpu_ms_mean") or 0.0) * summary.get("n_scans", 0) / 1e3
        final_n, online_n = final_n + f, online_n + o
        if difference:
            return Outcome(False, final_n, online_n, len(counts), steps, cpu_s, difference)
    poses = pose_columns([s.provenance for s in opened.values()])
    return Outcome(True, final_n, online_n, len(counts), steps, cpu_s, pose_columns=poses)
