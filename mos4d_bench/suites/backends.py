"""Where a suite's cells run: this process, a local process pool, or a Ray cluster.

A backend takes the cells still to run and the :class:`CellOps` that run them, and reports
each cell as it is written (``on_done(cell, path)``, ``path`` being ``summary.json`` or
``error.json``). Backends know nothing of the runner: they receive what they run. Results
do not depend on the backend: every cell and sequence is seeded from its config alone.

- ``local`` (default): ``jobs=1`` runs cells one after another in this process; ``jobs>1``
  runs one task per sequence of every cell, as Ray does, in a pool of spawned processes
  (nothing leaks from this process into them), each with ``cpu_count // jobs`` torch threads,
  so that the pool does not oversubscribe the cores, and one long cell (many
  sequences of a slow method) spreads over the whole pool instead of holding one process.
- ``ray``: one Ray task per sequence of every cell (``pip install "mos4d-bench[ray]"``).
  ``address`` joins a running cluster (``ray start --head`` on one machine, ``ray start
  --address HEAD:6379`` on the others, then ``--address HEAD:6379`` or ``auto`` here);
  without one a local Ray instance starts. Every node needs the package installed and
  the dataset at the same path. Unless ``shared_fs`` says the output folder is shared, a
  task writes to a scratch folder on its node and sends the files back, and this process
  writes them and sums each cell once its sequences are in.
"""

from __future__ import annotations

import importlib.util
import json
import multiprocessing
import os
import tempfile
import traceback
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mos4d_bench.results import write_json
from mos4d_bench.suites.spec import Cell

OnDone = Callable[[Cell, Path], None]


@dataclass(frozen=True)
class CellOps:
    """What a backend needs to run cells (module-level functions, so they pickle by reference)."""

    run_cell: Callable[..., Path]
    run_sequence: Callable[..., dict[str, Any]]
    finish_cell: Callable[[Cell], Path]
    record_failure: Callable[..., Path]
    missing_models: Callable[[Cell], list[str]]
    sequence_finished: Callable[[Cell, str], bool]
    sequence_dir: Callable[[Cell, str], Path]
BACKENDS = ("local", "ray")
RAY_HINT = 'the ray backend needs Ray: pip install "mos4d-bench[ray]"  (or: pip install "ray>=2.9")'


class BackendError(ValueError):
    """A backend that cannot start (e.g. Ray not installed, or no cluster at the address)."""


class LocalBackend:
    """Cells in this process (``jobs=1``) or in a pool of ``jobs`` spawned processes."""

    def __init__(self, jobs: int = 1, logger: Any = None) -> None:
        self.jobs = max(1, int(jobs))
        self.logger = logger

    def run(self, cells: list[Cell], force: bool, on_done: OnDone, ops: CellOps,
            sequences: list[str] | None = None) -> None:
        if self.jobs <= 1:
            for cell in cells:
                on_done(cell, ops.run_cell(cell, logger=self.logger, force=force, sequences=sequences))
            return
        threads = max(1, (os.cpu_count() or 1) // self.jobs)
        with ProcessPoolExecutor(max_workers=self.jobs, mp_context=multiprocessing.get_context("spawn"),
                                 initializer=_limit_threads, initargs=(threads,)) as pool:

            def submit(cell: Cell, name: str) -> Any:  # the output folder is this machine's
                return pool.submit(sequence_task, ops.run_sequence, cell, name, force, True)

            def next_done(pending: dict[Any, Any]) -> tuple[Any, dict[str, Any]]:
                future = next(iter(wait(pending, return_when=FIRST_COMPLETED).done))
                try:
                    return future, future.result()
                except Exception as exc:  # the worker itself died
                    return future, {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}

            run_sequences(cells, force, on_done, ops, submit, next_done, shared_fs=True, sequences=sequences)


def _limit_threads(threads: int) -> None:
    """Pool initializer: the torch intra-op threads of one worker."""
    import torch

    torch.set_num_threads(threads)


def _read_tree(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def sequence_task(run_sequence: Callable[..., Any], cell: Cell, name: str, force: bool,
                  shared_fs: bool) -> dict[str, Any]:
    """One sequence of one cell, on whichever node Ray picked; never raises.

    Returns ``{"files": {relative path: bytes}}`` (nothing when ``shared_fs``: written in place),
    or ``{"error": "Type: message", "traceback": ...}``.
    """
    try:
        if shared_fs:
            run_sequence(cell, name, force=force)
            return {"files": {}}
        with tempfile.TemporaryDirectory(prefix="mos4d-bench-") as scratch:
            run_sequence(cell, name, force=True, seq_dir=Path(scratch))
            return {"files": _read_tree(Path(scratch))}
    except Exception as exc:
        return {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}


class RayBackend:
    """One Ray task per sequence of each cell; cells are summed here as their sequences arrive.

    Args:
        address: a Ray cluster (``HOST:PORT`` or ``auto``); None starts a local instance.
        num_cpus: CPUs of a local instance (None: all); each task asks for ``task_cpus``.
        shared_fs: tasks write straight into the output folder (it is on a shared filesystem).
        task_cpus: CPUs each task reserves.
        init_kwargs: more ``ray.init`` arguments (e.g. ``runtime_env``).
    """

    def __init__(self, address: str | None = None, num_cpus: int | None = None, shared_fs: bool = False,
                 task_cpus: float = 1, init_kwargs: dict[str, Any] | None = None) -> None:
        self.address = address
        self.num_cpus = num_cpus
        self.shared_fs = shared_fs
        self.task_cpus = task_cpus
        self.init_kwargs = dict(init_kwargs or {})

    def _ray(self):
        try:
            import ray
        except ImportError:
            raise BackendError(RAY_HINT) from None
        if not ray.is_initialized():
            kwargs = {"address": self.address, "log_to_driver": False, **self.init_kwargs}
            if self.address is None and self.num_cpus is not None:
                kwargs["num_cpus"] = self.num_cpus
            try:
                ray.init(**kwargs)
            except ConnectionError as exc:
                raise BackendError(f"no Ray cluster at {self.address!r}: {exc}") from None
        return ray

    def run(self, cells: list[Cell], force: bool, on_done: OnDone, ops: CellOps,
            sequences: list[str] | None = None) -> None:
        if not cells:
            return
        ray = self._ray()
        task = ray.remote(num_cpus=self.task_cpus)(sequence_task)

        def submit(cell: Cell, name: str) -> Any:
            return task.remote(ops.run_sequence, cell, name, force, self.shared_fs)

        def next_done(pending: dict[Any, Any]) -> tuple[Any, dict[str, Any]]:
            ready, _ = ray.wait(list(pending), num_returns=1)
            try:
                return ready[0], ray.get(ready[0])
            except Exception as exc:  # the task's worker died
                return ready[0], {"error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc()}

        run_sequences(cells, force, on_done, ops, submit, next_done, self.shared_fs, sequences)


def run_sequences(cells: list[Cell], force: bool, on_done: OnDone, ops: CellOps,
                  submit: Callable[[Cell, str], Any],
                  next_done: Callable[[dict[Any, Any]], tuple[Any, dict[str, Any]]], shared_fs: bool,
                  sequences: list[str] | None = None) -> None:
    """Every unfinished sequence of every cell as one task; a cell is summed once its sequences are in.

    ``sequences``: run only these of each cell's sequences; a cell that still misses others is left
    partial (reported with its folder as the path), to be finished by a later run, here or elsewhere.

    ``submit(cell, name)`` starts :func:`sequence_task` somewhere and returns a handle;
    ``next_done(pending)`` waits for one handle of ``pending`` and returns it with its result.
    A sequence's files come back in the result unless ``shared_fs`` (then the task wrote them).
    A cell whose models are missing fails here, without a round trip; a failed sequence fails
    its cell (the first error is kept) and the other sequences still run.
    """
    pending: dict[Any, tuple[Cell, str]] = {}
    waiting: dict[str, set[str]] = {}
    errors: dict[str, tuple[str, str]] = {}

    def finish(cell: Cell) -> None:
        if cell.id not in errors and not all(ops.sequence_finished(cell, n) for n in cell.sequences):
            on_done(cell, cell.folder)  # partial: sequences outside the selection are still to run
            return
        if cell.id in errors:
            path = ops.record_failure(cell, *errors[cell.id])
        else:
            try:
                path = ops.finish_cell(cell)
            except Exception as exc:
                path = ops.record_failure(cell, exc, traceback.format_exc())
        on_done(cell, path)

    for cell in cells:
        missing = ops.missing_models(cell)
        if missing:
            errors[cell.id] = ("FileNotFoundError: " + "; ".join(missing), "")
            finish(cell)
            continue
        names = [n for n in cell.sequences if (force or not ops.sequence_finished(cell, n))
                 and (sequences is None or n in sequences)]
        waiting[cell.id] = set(names)
        for name in names:
            pending[submit(cell, name)] = (cell, name)
        if not names:
            finish(cell)
    while pending:
        handle, result = next_done(pending)
        cell, name = pending.pop(handle)
        if "error" in result:
            errors.setdefault(cell.id, (result["error"], result.get("traceback", "")))
        elif not shared_fs:
            _write_sequence(ops.sequence_dir(cell, name), result["files"])
        waiting[cell.id].discard(name)
        if not waiting[cell.id]:
            finish(cell)


def _write_sequence(target: Path, files: dict[str, bytes]) -> None:
    """Write a sequence's files sent back by a task; the summary goes last (it marks the sequence done)."""
    target.mkdir(parents=True, exist_ok=True)
    (target / "summary.json").unlink(missing_ok=True)
    for rel, data in files.items():
        if rel == "summary.json":
            continue
        path = target / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    if "summary.json" in files:
        summary = json.loads(files["summary.json"])
        if summary.get("predictions"):
            summary["predictions"] = str(target / "predictions")
        write_json(target / "summary.json", summary)


def make_backend(name: str = "local", jobs: int = 1, address: str | None = None, logger: Any = None,
                 **options: Any) -> LocalBackend | RayBackend:
    """A backend by name: ``local`` (``jobs`` processes) or ``ray`` (``address``, ``num_cpus``, ``shared_fs``)."""
    if name == "local":
        if address:
            raise BackendError("--address is for --backend ray")
        return LocalBackend(jobs, logger)
    if name == "ray":
        if importlib.util.find_spec("ray") is None:
            raise BackendError(RAY_HINT)
        return RayBackend(address=address, **options)
    raise BackendError(f"unknown backend {name!r}; known: {', '.join(BACKENDS)}")
