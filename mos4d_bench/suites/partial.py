"""Results that accumulate: the finished sequences of unfinished cells, committed beside their table.

A long cell (48 sequences of a slow method) outlives a sitting or a machine. Every leaderboard build
writes each finished sequence of a ``partial`` cell to ``OUT/NAME.partial/CELL/seq_XX.json.gz``: its
summary and per-scan rows, under the cell's fingerprint and parameters; a finished cell's files are
dropped (its row and per-scan counts are in the table then), files of other code stay until their
sequence runs again. A clone, or another machine, restores
the sequences whose fingerprint and parameters are current into its run folder
(:func:`restore_partial`, by ``leaderboard --only-stale``) and runs only the rest, all of them or a
``--sequences`` share. One file per sequence: machines that each commit their own share merge without
conflicts in these files.

A sequence whose code alone moved (its weights, inputs, parameters and scans did not) is probed like a
committed row (:func:`revalidate_partial`, by ``leaderboard --revalidate``): identical per-scan counts on
the probe give its file today's fingerprint, so that a kernel's refactor does not cost hours of shares.
"""

from __future__ import annotations

import gzip
import io
import json
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any

import pandas as pd

from mos4d_bench.results import read_json, to_jsonable, write_json
from mos4d_bench.suites.cells import PARTIAL, sequence_dir, sequence_finished, shown_params
from mos4d_bench.suites.files import expand_cells, slug
from mos4d_bench.suites.intervals import counts_of
from mos4d_bench.suites.maps import UNITS
from mos4d_bench.suites.restore import comparable
from mos4d_bench.suites.revalidate import Outcome, moved_beyond_code, probe_cell
from mos4d_bench.suites.spec import Cell, Suite

SUFFIX = ".partial"  # OUT/NAME.partial/


def ledger_dir(out: str | Path, stem: str) -> Path:
    return Path(out) / f"{stem}{SUFFIX}"


def _entry_path(folder: Path, cell_id: str, sequence: str) -> Path:
    return folder / slug(cell_id) / f"seq_{slug(sequence)}.json.gz"


def _write_gz(path: Path, record: dict[str, Any]) -> None:
    """Byte-stable (no time stamp in the gzip header): an unchanged sequence keeps its committed bytes."""
    path.parent.mkdir(parents=True, exist_ok=True)
    data = gzip.compress(json.dumps(to_jsonable(record), sort_keys=True).encode(), mtime=0)
    if not (path.is_file() and path.read_bytes() == data):
        path.write_bytes(data)


def _read(path: Path) -> dict[str, Any]:
    return json.loads(gzip.decompress(path.read_bytes()))


def write_partial(suite: Suite, board_status: dict[str, str], runs: str | Path, out: str | Path) -> int:
    """Add the finished sequences in ``runs`` of ``suite``'s partial cells to its ledger; returns how many
    sequences the ledger holds. A finished cell's files go (its row holds it now), and a removed cell's;
    others stay, those of other code included (never taken back, and replaced when their sequence runs
    again), so a build that did not run a cell's sequences loses none of them."""
    folder = ledger_dir(out, suite.stem)
    cells = expand_cells(suite, runs, resolve=False)
    for cell in cells:
        status = str(board_status.get(cell.id, ""))
        if status == "ok":
            shutil.rmtree(folder / slug(cell.id), ignore_errors=True)
        if not status.startswith(PARTIAL):
            continue
        for name in cell.sequences:
            if not sequence_finished(cell, name):
                continue
            seq = sequence_dir(cell, name)
            summary = read_json(seq / "summary.json")
            path = _entry_path(folder, cell.id, name)
            if summary.get("restored") and path.is_file():  # taken from this very ledger: its file is there
                continue
            summary = {k: v for k, v in summary.items() if k not in ("cell", "restored")}
            units = {"map_units": (seq / UNITS).read_text()} if cell.maps else {}  # a map-scored cell's units
            _write_gz(path,
                      {"cell": cell.id, "sequence": name, "fingerprint": cell.fingerprint,
                       "params": shown_params(cell.params, cell.folder.parent), "summary": summary,
                       "per_scan": (seq / "per_scan.csv").read_text(), **units})
    if not folder.is_dir():
        return 0
    known = {slug(c.id) for c in cells}
    for sub in folder.iterdir():
        if sub.is_dir() and (sub.name not in known or not any(sub.iterdir())):
            shutil.rmtree(sub)
    held = len(list(folder.rglob("*.json.gz")))
    if not held:
        shutil.rmtree(folder)
    return held


def restore_partial(suite: Suite, runs: str | Path, out: str | Path, data: str | Path | None = None) -> int:
    """Write into ``runs`` every committed sequence of ``suite`` whose cell has the fingerprint and parameters
    the current code gives it and whose folder there is not finished yet; returns how many."""
    folder = ledger_dir(out, suite.stem)
    if not folder.is_dir():
        return 0
    restored = 0
    for cell in expand_cells(suite, runs, data, resolve=False):
        for name in cell.sequences:
            path = _entry_path(folder, cell.id, name)
            if not path.is_file() or sequence_finished(cell, name):
                continue
            record = _read(path)
            if record.get("fingerprint", {}).get("sha256") != cell.fingerprint["sha256"] \
                    or comparable(record.get("params")) != comparable(cell.params):
                continue  # made by other code, weights or settings: the sequence runs again
            if cell.maps is not None and "map_units" not in record:
                continue
            seq = sequence_dir(cell, name)
            seq.mkdir(parents=True, exist_ok=True)
            (seq / "per_scan.csv").write_text(record["per_scan"])
            if cell.maps is not None:
                (seq / UNITS).write_text(record["map_units"])
            write_json(seq / "summary.json", {**record["summary"], "cell": cell.to_dict(),
                                              "restored": {"from": str(path)}})  # last: it marks the sequence done
            restored += 1
    return restored


def _code_alone_moved(record: dict[str, Any], cell: Cell) -> bool:
    """The committed sequence ran under other code, with today's weights, inputs and parameters, and no
    probe under today's code has failed on it yet."""
    then, now = record.get("fingerprint") or {}, cell.fingerprint
    if then.get("sha256") == now["sha256"] or then.get("code") in (None, now["code"]):
        return False
    return moved_beyond_code(then, record.get("params"), record.get("revalidation"), cell) is None


def revalidate_partial(suite: Suite, runs: str | Path, out: str | Path, data: str | Path | None, work: str | Path,
                       commit: str) -> list[tuple[str, str, Outcome]]:
    """Probe every committed sequence of ``suite``'s ledger whose code alone moved (:mod:`~mos4d_bench.suites.
    revalidate`, the sequence as a cell of its own); identical counts write today's fingerprint into its file,
    a difference records the probe there (the sequence runs again). Map-scored cells are not probed: per-scan
    counts cannot check their map units. Returns ``(cell id, sequence, outcome)`` for each probe."""
    folder = ledger_dir(out, suite.stem)
    if not folder.is_dir():
        return []
    probed: list[tuple[str, str, Outcome]] = []
    built: dict[str, Cell] | None = None
    for cell in expand_cells(suite, runs, data, resolve=False):
        if cell.maps is not None:
            continue
        for name in cell.sequences:
            path = _entry_path(folder, cell.id, name)
            if not path.is_file() or not _code_alone_moved(record := _read(path), cell):
                continue
            if built is None:  # builds a synthetic world if needed, once
                built = {c.id: c for c in expand_cells(suite, runs, data)}
            full = built[cell.id]
            one = replace(full, dataset=replace(full.dataset, sequences=[name]))
            counts = counts_of(pd.read_csv(io.StringIO(record["per_scan"])), name)
            outcome = probe_cell(one, counts, work)
            revised = {**record, "revalidation": outcome.record(cell.fingerprint["code"], commit)}
            if outcome.ok:
                revised["fingerprint"] = cell.fingerprint
            _write_gz(path, revised)
            probed.append((cell.id, name, outcome))
    return probed
