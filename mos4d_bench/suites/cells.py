"""A suite's cells, each run in isolation: its sequences, then the sums over them.

:func:`run_cell` is a pure function of a :class:`~mos4d_bench.suites.spec.Cell` (from
:func:`~mos4d_bench.suites.files.expand_cells`) returning the path it wrote, so any executor
can run cells. A cell is its sequences (:func:`run_sequence`, each written to
``CELL/seq_XX/``) followed by :func:`finish_cell` (the sums over them), so a backend may
also run the sequences of one cell apart (:mod:`mos4d_bench.suites.backends`). Re-running a
suite skips finished cells; a failed cell leaves its traceback in ``CELL/error.json`` and is
tried again on the next run.
"""

from __future__ import annotations

import functools
import json
import traceback
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from mos4d_bench.datasets import open_sequence
from mos4d_bench.datasets.poses import pose_columns
from mos4d_bench.method import make_method, method_class
from mos4d_bench.provenance import git_commit, provenance
from mos4d_bench.results import aggregate, read_json, write_json
from mos4d_bench.run_census import add_fp_shares
from mos4d_bench.runner import run
from mos4d_bench.scoring.census import CensusCapture
from mos4d_bench.scoring.submission import write_submission_zip
from mos4d_bench.suites import maps as map_units
from mos4d_bench.suites.files import slug
from mos4d_bench.suites.identity import IGNORED, cell_state, method_params, same_config
from mos4d_bench.suites.models import OUT_REF, missing_models, shown_path
from mos4d_bench.suites.restore import RESTORED_COUNTS
from mos4d_bench.suites.spec import Cell

PARTIAL = "partial"  # a cell some of whose sequences finished: no figures until all have (never ranked nor judged)


@functools.cache
def started_commit() -> str:
    """The commit this process's code came from, read when it first runs a cell (its modules are
    imported by then), not when a cell finishes: a cell that ran for an hour across a commit ran the
    older code."""
    return git_commit()


def cell_finished(cell: Cell) -> bool:
    """True when the cell's summary exists and was made from this very config and code (resume skips it)."""
    return cell_state(cell)[0] == "ok"


def sequence_dir(cell: Cell, name: str) -> Path:
    return cell.folder / f"seq_{slug(name)}"


def sequence_finished(cell: Cell, name: str) -> bool:
    """True when the sequence's summary exists and was made from this very cell config, whichever other
    sequences the cell listed then and whichever suite it was in: a sequence's run reads that sequence
    alone (the method is reset for it), so a split that grows (a suite's ``sequences`` extended, or a
    new version of it whose run folder was given the old one's sequences) runs only its new sequences."""
    path = sequence_dir(cell, name) / "summary.json"
    try:
        return path.is_file() and same_config(_one_sequence(read_json(path).get("cell", {})),
                                              _one_sequence(cell.to_dict()), IGNORED + ("suite",))
    except (OSError, ValueError):
        return False


def _one_sequence(config: dict[str, Any]) -> dict[str, Any]:
    """A cell config without its list of sequences (what one sequence's results do not depend on)."""
    dataset = config.get("dataset")
    if not isinstance(dataset, dict):
        return config
    return {**config, "dataset": {k: v for k, v in dataset.items() if k != "sequences"}}


def check_models(cell: Cell) -> None:
    """Fail early, naming the training command, when a model the cell uses has no weights."""
    missing = missing_models(cell)
    if missing:
        raise FileNotFoundError("; ".join(missing))


def run_sequence(cell: Cell, name: str, method: Any = None, logger: Any = None, force: bool = False,
                 seq_dir: Path | None = None) -> dict[str, Any]:
    """Run one sequence of a cell (or reuse its finished summary); raises when it fails.

    Args:
        method: a method to reuse (made from the cell's config when None).
        seq_dir: where to write (default ``CELL/seq_XX``; a backend may write elsewhere and move it).
    """
    started_commit()
    if seq_dir is None:
        if not force and sequence_finished(cell, name):
            return read_json(sequence_dir(cell, name) / "summary.json")
        seq_dir = sequence_dir(cell, name)
    check_models(cell)
    ds, ev = cell.dataset, cell.evaluation
    max_range = float("inf") if ev.max_range is None else ev.max_range
    method = method if method is not None else make_method(cell.method, **method_params(cell))
    seq = open_sequence(ds.root, name, format=ds.format, frames=ds.frames_of(name), poses=ds.poses or "file",
                        **ds.options)
    run_logger = logger.for_run(f"{cell.id}/{name}") if logger is not None else None
    labels = map_units.FinalLabels() if cell.maps else None  # a map-scored cell also keeps the final labels
    # counts the labels in the same pass (compare's fp share), and hands the map-scored cell's labels on
    census = CensusCapture(ev.min_range, max_range, then=labels)
    summary = run(method, seq, out=seq_dir, min_range=ev.min_range, max_range=max_range,
                  export_predictions=cell.export_predictions, logger=run_logger, seed=cell.seed, capture=census)
    if cell.maps:
        summary["maps"] = map_units.evaluate(cell, seq, labels, seq_dir)
    summary.update(level="sequence", cell=cell.to_dict())
    write_json(Path(seq_dir) / "summary.json", summary)
    return add_fp_shares(seq_dir, summary, census.rows)


def finish_cell(cell: Cell) -> Path:
    """Sum the cell's finished sequences into ``CELL/summary.json`` (and its submission zip); raises on failure."""
    cell_dir = cell.folder
    names = cell.sequences
    unfinished = [n for n in names if not sequence_finished(cell, n)]
    if unfinished:
        raise RuntimeError(f"sequences {unfinished} of cell {cell.id} have no summary")
    summaries = [read_json(sequence_dir(cell, n) / "summary.json") for n in names]
    total = aggregate(summaries, [sequence_dir(cell, n) / "per_scan.csv" for n in names])
    if cell.maps:
        total["maps"] = map_units.cell_maps(cell)
    total.update(level="cell", status="ok", cell=cell.to_dict(),
                 provenance={**provenance(cell.seed), "git_commit": started_commit()},
                 suite=cell.suite, seed=cell.seed)
    if cell.submission_zip and cell.export_predictions:
        folders = {n: sequence_dir(cell, n) / "predictions" for n in names}
        description = {"method": cell.method, "params": cell.params, "suite": cell.suite,
                       "git_commit": started_commit()}
        total["submission_zip"] = str(write_submission_zip(cell_dir, folders, description))
    write_json(cell_dir / "summary.json", total)
    (cell_dir / "error.json").unlink(missing_ok=True)
    (cell_dir / RESTORED_COUNTS).unlink(missing_ok=True)  # a restored cell run again: its own counts now
    return cell_dir / "summary.json"


def run_cell(cell: Cell, logger: Any = None, force: bool = False,
             sequences: list[str] | None = None) -> Path:
    """Run one cell; returns its ``summary.json``, or its ``error.json`` when it failed, or its folder when
    ``sequences`` (only these of its sequences) left others to run: the cell is partial.

    Never raises for a method's failure: the traceback goes to ``error.json`` so the
    other cells run on and nothing already written is lost. Finished sequences of a
    cell (same config) are reused, so an interrupted cell resumes where it stopped.
    """
    from mos4d_bench.method import make_method

    if cell_finished(cell) and not force:
        return cell.folder / "summary.json"
    started_commit()
    try:
        check_models(cell)
        method = make_method(cell.method, **method_params(cell))
        for name in cell.sequences:
            if sequences is None or name in sequences:
                run_sequence(cell, name, method=method, logger=logger, force=force)
        if not all(sequence_finished(cell, n) for n in cell.sequences):
            return cell.folder
        return finish_cell(cell)
    except Exception as exc:  # a failed cell is recorded, never fatal to the suite
        return record_failure(cell, exc, traceback.format_exc())


def record_failure(cell: Cell, exc: BaseException | str, tb: str) -> Path:
    """``CELL/error.json``; ``exc`` is an exception or its ``"Type: message"`` text (from another machine)."""
    path = cell.folder / "error.json"
    error = exc if isinstance(exc, str) else f"{type(exc).__name__}: {exc}"
    write_json(path, {"status": "failed", "error": error, "traceback": tb, "cell": cell.to_dict(),
                      "date": datetime.now(timezone.utc).isoformat(timespec="seconds")})
    return path


def sequences_cpu_mean(cell_dir: Path) -> float | None:
    """A multi-sequence cell's CPU time per step, exactly: its sequences' means weighted by their steps.

    (The cell's summary has no CPU figures when it spans sequences: a median cannot be merged
    from medians, a mean can.)
    """
    total = steps = 0.0
    for path in sorted(cell_dir.glob("seq_*/summary.json")):
        s = read_json(path)
        if s.get("cpu_ms_mean") is None or not s.get("n_scans"):
            return None
        total, steps = total + s["cpu_ms_mean"] * s["n_scans"], steps + s["n_scans"]
    return total / steps if steps else None


def stale_error(state: str, commit: str) -> str | None:
    """A finished cell's error column: none when current, else that it is stale and the commit it ran at."""
    return None if state == "ok" else f"stale: code or weights changed since it ran (commit {commit[:10]})"


def ran_identity(fingerprint: dict[str, Any]) -> dict[str, Any]:
    """The fingerprint a row's numbers were made under, whole and in parts: ``ran_code`` (the code's) and
    ``ran_inputs`` (its weights and folders), so that ``leaderboard --check`` can tell a cell whose code alone
    moved (revalidate it) from one whose inputs changed (re-run it)."""
    inputs = {"weights": fingerprint.get("weights") or [], "folders": fingerprint.get("folders") or [],
              **({"maps": fingerprint["maps"]} if fingerprint.get("maps") else {})}  # a map-scored cell's evaluation
    return {"ran_fingerprint": fingerprint.get("sha256"), "ran_code": fingerprint.get("code"),
            "ran_inputs": json.dumps(inputs, sort_keys=True) if "weights" in fingerprint else None}


def ran_fingerprint(row: dict[str, Any]) -> dict[str, Any]:
    """The fingerprint a committed row ran under, rebuilt from its columns (:func:`ran_identity`'s inverse)."""
    fingerprint: dict[str, Any] = {"sha256": row.get("ran_fingerprint")}
    try:
        inputs = json.loads(row["ran_inputs"]) if isinstance(row.get("ran_inputs"), str) else None
    except ValueError:
        inputs = None
    if isinstance(row.get("ran_code"), str) and isinstance(inputs, dict):
        fingerprint.update(code=row["ran_code"], weights=inputs.get("weights") or [],
                           **{k: inputs[k] for k in ("folders", "maps") if inputs.get(k)})
    return fingerprint


def shown_params(value: Any, out: str | Path | None = None) -> Any:
    """Parameters as a table shows them: a path made from the suite's output folder ``out`` spelled
    ``{out}/...`` as the suite file does (the same on every machine and in every scratch run, e.g. a
    revalidation's), other absolute paths inside the working directory made relative (a table travels
    between checkouts; restoring compares paths by file name, the fingerprint by content)."""
    if isinstance(value, dict):
        return {k: shown_params(v, out) for k, v in value.items()}
    if isinstance(value, list):
        return [shown_params(v, out) for v in value]
    if not isinstance(value, str):
        return value
    if out is not None and (value == str(out) or value.startswith(f"{out}/")):
        return OUT_REF + value[len(str(out)):]
    return shown_path(value) if value.startswith("/") else value


def cell_row(cell: Cell) -> dict[str, Any]:
    """The cell's leaderboard row, from its summary or its error record."""
    params = json.dumps(shown_params(cell.params, cell.folder.parent), sort_keys=True)
    base = {"cell": cell.id, "method": cell.method, "params": params,
            "role": cell.role, "fingerprint": cell.fingerprint.get("sha256")}
    cell_dir = cell.folder
    state, s = cell_state(cell)
    if s is not None and s.get("restored"):  # taken back from a committed table (mos4d_bench.suites.restore)
        figures = s["restored"]["figures"]
        error = stale_error(state, s["restored"].get("commit") or "unknown")
        record = json.loads(figures["revalidation"]) if isinstance(figures.get("revalidation"), str) else {}
        if error and record.get("ok") is False:  # mos4d_bench.suites.revalidate
            error += f"; its revalidation at {record.get('commit')} differs: {record.get('first_difference')}"
        return {**base, **figures, "status": state, "error": error, **ran_identity(s["cell"]["fingerprint"])}
    if s is not None:  # ok, or stale: the numbers of older code, shown as such with the commit they ran at
        keys = ("iou_final", "iou_online", "precision", "recall", "f1", "latency_ms_p50", "latency_ms_p99", "hz",
                "cpu_ms_p50", "cpu_ms_mean", "peak_rss_mb", "n_scans")
        commit = (s.get("provenance") or {}).get("git_commit", "unknown")
        error = stale_error(state, commit)
        imported = {"imported": bool(s["method"].get("imported", False)), "timed": bool(s["method"].get("timed", True))}
        figures = {k: s.get(k) for k in keys}
        if s.get("maps"):  # a map-scored cell: SA, DA, AA, HA and its map points of each kind
            figures.update({k: s["maps"].get(k) for k in map_units.FIGURES})
        if figures["cpu_ms_mean"] is None:
            figures["cpu_ms_mean"] = sequences_cpu_mean(cell_dir)
        # The numbers the method ran at, wherever they came from (mos4d's N and dt from its weights):
        # what a sweep's lines are labelled by when the cell's own params do not name them.
        settings = {k: v for k, v in (s["method"].get("params") or {}).items()
                    if isinstance(v, (int, float)) and not isinstance(v, bool)}
        return {**base, "settings": json.dumps(settings, sort_keys=True), "oracle": s["method"]["oracle"],
                **imported, **figures,
                **pose_columns(s.get("datasets") or [s.get("dataset")]), "status": state,
                "error": error, "commit": commit[:10],
                **ran_identity((s.get("cell") or {}).get("fingerprint") or {})}
    try:
        cls = method_class(cell.method)
        oracle, imported = bool(getattr(cls, "oracle", False)), bool(getattr(cls, "imported", False))
    except Exception:  # the method does not even import here: its row still shows, failed
        oracle = imported = False
    missing = missing_models(cell)
    if missing:  # a declared state, not a failure: the row names the command that makes its weights
        return {**base, "oracle": oracle, "imported": imported, "status": "needs training", "error": "; ".join(missing)}
    if state != "failed":  # e.g. another process's part of the suite (--cells), or interrupted: nothing failed
        names = cell.sequences
        done = sum(sequence_finished(cell, n) for n in names)
        status = f"{PARTIAL} {done}/{len(names)} sequences" if done else "not run"
        return {**base, "oracle": oracle, "imported": imported, "status": status, "error": None}
    error = read_json(cell_dir / "error.json")["error"]
    return {**base, "oracle": oracle, "imported": imported, "status": "failed", "error": error}
