"""The runner: the only loop. It drives a method through :class:`~mos4d_bench.env.ReplayEnv`.

Per scan: hand an oracle its ground truth, time ``method.step`` (synchronising CUDA when
the method runs on a GPU), step the env (which validates and scores), then record what
the env finalised: per-scan rows, exported predictions, rerun streams. Methods never time
themselves and never see labels unless they are oracles.

>>> import tempfile
>>> from mos4d_bench.datasets import open_sequence
>>> from mos4d_bench.testing import write_toy_sequence
>>> seq = open_sequence(write_toy_sequence(tempfile.mkdtemp(), n_scans=3, n_points=300), "00")
>>> run("oracle", seq)["iou_final"]
1.0
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mos4d_bench.datasets import Sequence
from mos4d_bench.datasets.poses import describe
from mos4d_bench.datasets.writer import export_predictions as write_prediction
from mos4d_bench.env import ReplayEnv
from mos4d_bench.method import Method, make_method
from mos4d_bench.provenance import provenance
from mos4d_bench.results import write_json
from mos4d_bench.scoring.latency import LatencyRecorder, PeakMemory, load_average
from mos4d_bench.scoring.records import ScanRecord
from mos4d_bench.scoring.validation import MethodOutputError
from mos4d_bench.seeding import seed_everything
from mos4d_bench.types import StepOutput
from mos4d_bench.viz.rerun_log import NullLogger


def describe_method(method: Method, spec: str | None = None) -> dict[str, Any]:
    cls = type(method)
    return {"name": method.name, "spec": spec, "params": method.params(), "param_sources": method.param_sources(),
            "oracle": bool(method.oracle), "imported": bool(getattr(method, "imported", False)),
            "timed": bool(getattr(method, "timed", True)), "horizon": int(method.horizon), "device": str(method.device),
            "class": f"{cls.__module__}:{cls.__qualname__}"}


class _PerScanWriter:
    """Streams per-scan rows to CSV as scans become final (nothing per scan is kept in memory).

    Rows go to ``per_scan.csv.partial`` until :meth:`commit`, so a folder never shows a
    ``per_scan.csv`` without its ``summary.json``; a failed run keeps the partial rows.
    """

    def __init__(self, path: Path | None) -> None:
        self._file = None
        self.path = path
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self.partial = path.with_name(path.name + ".partial")
            self._file = open(self.partial, "w", newline="")  # noqa: SIM115 (open for the whole run)
            self._writer = csv.writer(self._file)
            self._writer.writerow(ScanRecord.columns())

    def write(self, record: dict[str, Any], latency_ms: float | None) -> None:
        if self._file is None:
            return
        self._writer.writerow(ScanRecord.of(record, latency_ms).csv_row())

    def close(self) -> None:
        if self._file is not None:
            self._file.close()

    def commit(self) -> None:
        if self.path is not None:
            self.partial.replace(self.path)


class _Clock:
    """Times ``method.step`` (synchronising CUDA, whose kernels run asynchronously)."""

    def __init__(self, device: str, timed: bool = True) -> None:
        self.cuda = str(device).startswith("cuda") and timed
        self.timed = timed
        self.recorder = LatencyRecorder()
        if self.cuda:
            import torch

            torch.cuda.reset_peak_memory_stats()

    def step(self, method: Method, obs: dict[str, Any]) -> tuple[StepOutput, float | None]:
        if not self.timed:  # labels computed elsewhere (imported): replaying them is no latency of the method
            action = method.step(obs)
            return (action if isinstance(action, StepOutput) else StepOutput(np.asarray(action))), None
        t0, c0 = time.perf_counter(), time.process_time()
        action = method.step(obs)
        if self.cuda:
            import torch

            torch.cuda.synchronize()
        seconds = time.perf_counter() - t0
        self.recorder.add(seconds, time.process_time() - c0)
        if not isinstance(action, StepOutput):
            action = StepOutput(np.asarray(action))
        return action, seconds * 1e3

    def peak_gpu_mb(self) -> float | None:
        if not self.cuda:
            return None
        import torch

        return torch.cuda.max_memory_allocated() / 2**20


def _check_can_run(method: Method, sequence: Sequence) -> None:
    if method.needs_poses and not sequence.has_poses:
        raise ValueError(f"method {method.name!r} needs poses, but sequence {sequence.name} has none (pose source: "
                         f"{describe(sequence.provenance.get('pose_source'))}); give --poses kiss-icp or a poses file")
    if method.oracle and not sequence.has_labels:
        raise ValueError(f"method {method.name!r} is an oracle, but sequence {sequence.name} has no labels")


class _NoCapture:
    """Keeps no scan (what a run without ``capture`` gets)."""

    def stepped(self, index: int, points: np.ndarray, labels: np.ndarray | None) -> None:
        pass

    def finalized(self, index: int, moving: np.ndarray) -> None:
        pass


class _Recorder:
    """Everything a run keeps as scans become final: per-scan rows, predictions, rerun streams, chosen scans."""

    def __init__(self, out: Path | None, sequence: Sequence, export_predictions: bool, logger: Any,
                 capture: Any) -> None:
        self.rows = _PerScanWriter(out / "per_scan.csv" if out else None)
        self.pred_root = out / "predictions" if out and export_predictions else None
        self.sequence = sequence
        self.logger = logger
        self.capture = capture
        self.latency: dict[int, float | None] = {}

    def stepped(self, obs: dict[str, Any], action: StepOutput, info: dict[str, Any], reward: float,
                latency_ms: float | None) -> None:
        index = info["scan_index"]
        self.latency[index] = latency_ms
        self.capture.stepped(index, obs["points"], info["labels"])
        if self.logger.enabled:
            self.logger.log_scan(index, obs["points"], obs["pose"], info["labels"], np.asarray(action.scores) > 0.5)
            self.logger.log_metrics(index, reward, latency_ms)

    def finalized(self, records: list[dict[str, Any]]) -> None:
        for record in records:
            self.rows.write(record, self.latency.pop(record["scan_index"], None))
            self.capture.finalized(record["scan_index"], record["moving"])
            if self.pred_root is not None:
                write_prediction(self.pred_root, self.sequence.name, record["scan_index"], record["moving"].view(bool),
                                 record["source_index"], record["n_source"])

    def close(self) -> None:
        self.rows.close()

    def commit(self) -> None:
        self.rows.commit()


def _replay(method: Method, env: ReplayEnv, clock: _Clock, recorder: _Recorder, seed: int,
            on_step: Callable[[int, int], None] | None) -> None:
    """The loop: observation -> method -> env, until the env (and its flush step) is done."""
    n_total, n_done = len(env.sequence), 0
    obs, info = env.reset(seed=seed)
    while True:
        if method.oracle:
            truth = info["truth"] or {}
            method.see_truth(truth.get("labels"), truth.get("semantic"))
        if env.flushing:
            action, latency_ms = StepOutput(np.zeros(0, np.float32), method.flush()), None
        else:
            action, latency_ms = clock.step(method, obs)
        scan_obs = obs
        obs, reward, terminated, _, info = env.step(action)
        if info["scan_index"] >= 0:
            recorder.stepped(scan_obs, action, info, reward, latency_ms)
            n_done += 1
            if on_step:
                on_step(n_done, n_total)
        recorder.finalized(info["finalized"])
        if terminated:
            break
    if method.horizon == 0:
        # The env has no flush step for online methods; their flush may revise nothing.
        late = method.flush()
        if late:
            raise MethodOutputError(method.name, -1, f"flush() returned revisions of scans {sorted(late)} "
                                    "but the method's horizon is 0 (online only)")


def _latency_parts(method: Method) -> dict[str, float] | None:
    """The method's own split of its step (mapmos: map update, network, belief), mean ms per step; None
    for a method that keeps none. Its parts are timed inside the step, so they sum to at most its latency."""
    parts = getattr(method, "latency_parts", None)
    return {k: round(float(v), 4) for k, v in parts().items()} if callable(parts) else None


def _summarise(env: ReplayEnv, method: Method, spec: str | None, clock: _Clock, wall: float, seed: int,
               memory: PeakMemory, load: tuple[float | None, float | None]) -> dict[str, Any]:
    scores = env.scorer.result()
    final, online = scores["final"], scores["online"]
    labeled = scores["n_labeled_scans"] > 0  # without labels there is no IoU to report, not an IoU of 0

    def known(value: float) -> float | None:
        return value if labeled else None

    return {
        "level": "run",
        "status": "ok",
        "iou_online": known(online["iou"]),
        "iou_final": known(final["iou"]),
        "precision": known(final["precision"]),
        "recall": known(final["recall"]),
        "f1": known(final["f1"]),
        "tp": final["tp"], "fp": final["fp"], "fn": final["fn"],
        **clock.recorder.summary(),
        **clock.recorder.cpu_summary(),
        "latency_measured": clock.timed,  # False: imported labels, latency not measured (None above)
        "latency_parts_ms": _latency_parts(method),
        "n_scans": scores["n_scans"],
        "n_labeled_scans": scores["n_labeled_scans"],
        "peak_rss_mb": memory.peak_mb(),  # this run's own peak, not the process's
        "rss_start_mb": memory.start_mb,
        "memory_measurement": memory.method,
        "peak_gpu_mb": clock.peak_gpu_mb(),
        "load_average": {"start": load[0], "end": load[1]},
        "wall_s": wall,
        "online": online,
        "final": final,
        "evaluation": scores["evaluation"],
        "method": describe_method(method, spec),
        "dataset": env.sequence.provenance,
        "provenance": provenance(seed),
        "seed": seed,
    }


def run(method: str | Method, sequence: Sequence, *, out: str | Path | None = None, min_range: float = 0.0,
        max_range: float = float("inf"), export_predictions: bool = False, logger: Any = None, seed: int = 0,
        on_step: Callable[[int, int], None] | None = None, capture: Any = None) -> dict[str, Any]:
    """Run one method over one sequence and score it.

    Args:
        method: a :class:`~mos4d_bench.method.Method` or a spec ``"NAME:k=v,..."``.
        sequence: an open :class:`~mos4d_bench.datasets.Sequence`.
        out: folder for ``summary.json``, ``per_scan.csv`` and (with ``export_predictions``)
            ``predictions/sequences/XX/predictions/NNNNNN.label``; None writes nothing.
        min_range, max_range: evaluation range (m from the sensor).
        export_predictions: write the final predictions in the official layout.
        logger: a :class:`~mos4d_bench.viz.RerunLogger` (default: records nothing).
        seed: seeds Python, NumPy and torch before the method is reset.
        on_step: called with (scans done, scans total) after each scan, e.g. for a progress bar.
        capture: receives ``stepped(index, points, labels)`` and ``finalized(index, moving)``
            for every scan, e.g. a :class:`~mos4d_bench.viz.run_plots.ScanCapture` keeping chosen
            scans for ``run --plot`` (not imported here: pictures are no part of a result's code).

    Returns:
        The summary (also written to ``out/summary.json``): ``iou_online``, ``iou_final``,
        ``precision``, ``recall``, ``f1``, latency figures, ``peak_rss_mb``, breakdowns and provenance.
    """
    spec = method if isinstance(method, str) else None
    method = make_method(method)
    out = None if out is None else Path(out)
    _check_can_run(method, sequence)
    if out is not None:  # a run into a used folder must not leave the old results beside its new ones
        for stale in ("summary.json", "error.json", "per_scan.csv"):
            (out / stale).unlink(missing_ok=True)
    clock = _Clock(method.device, timed=bool(getattr(method, "timed", True)))
    env = ReplayEnv(sequence=sequence, horizon=method.horizon, min_range=min_range, max_range=max_range,
                    method_name=method.name, oracle_info=method.oracle)
    memory = PeakMemory().start()
    load_start = load_average()
    seed_everything(seed)
    method.reset(env.sequence_info)
    recorder = _Recorder(out, sequence, export_predictions, logger or NullLogger(), capture or _NoCapture())
    started = time.perf_counter()
    try:
        _replay(method, env, clock, recorder, seed, on_step)
    except BaseException as exc:
        recorder.close()
        if out is not None:  # what was computed stays (per_scan.csv.partial), marked failed
            write_json(out / "error.json", {"status": "failed", "error": f"{type(exc).__name__}: {exc}",
                                             "rows_written": env.scorer.n_scans,
                                             "partial_rows": "per_scan.csv.partial",
                                             "method": describe_method(method, spec),
                                             "dataset": sequence.provenance})
        raise
    recorder.close()
    recorder.commit()
    summary = _summarise(env, method, spec, clock, time.perf_counter() - started, seed, memory,
                         (load_start, load_average()))
    if recorder.pred_root is not None:
        summary["predictions"] = str(recorder.pred_root)
    if out is not None:
        write_json(out / "summary.json", summary)
    return summary
