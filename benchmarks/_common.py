"""Timing helpers shared by the benchmarks: interleaved runs, same-run ratios, load, memory.

A benchmark's headline is a ratio to a reference run side by side in the same process:
the two are run alternately (A, B, A, B, ...) so that load on a shared machine hits both
alike, and the ratio is the median of the per-pair ratios. Absolute figures are printed
for context with the load average; the last line holds the ``key=value`` figures.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import threading
import time
from collections.abc import Callable


def load_average() -> str:
    """The 1, 5 and 15 minute load averages as text (``n/a`` where the OS has none)."""
    if not hasattr(os, "getloadavg"):
        return "n/a"
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def parse(parser: argparse.ArgumentParser, quick: dict[str, object]) -> argparse.Namespace:
    """The script's arguments, with ``--quick``: seconds on small data (``quick`` sets those arguments).

    CI runs every benchmark with ``--quick`` so that none of them rots; its figures are not judged.
    """
    parser.add_argument("--quick", action="store_true",
                        help="seconds on small data, to check the script runs (its figures mean nothing)")
    args = parser.parse_args()
    if args.quick:
        for key, value in quick.items():
            setattr(args, key, value)
    return args


def header(extra: str = "") -> None:
    """One line of context: Python, machine, CPUs, load average (and whatever ``extra`` adds)."""
    print(f"python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} CPUs, "
          f"load average {load_average()}" + (f", {extra}" if extra else ""))


def interleaved(runs: dict[str, Callable[[], object]], repeats: int, warmup: int = 1) -> dict[str, list[float]]:
    """Wall seconds of each callable, run in turn ``repeats`` times (after ``warmup`` untimed rounds).

    Args:
        runs: name -> callable; called in this order, once per round.
        repeats: timed rounds.
        warmup: untimed rounds first (page cache, lazy imports, allocator).

    Returns:
        name -> the list of per-round wall times (s), rounds aligned across names.
    """
    for _ in range(warmup):
        for fn in runs.values():
            fn()
    times: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(repeats):
        for name, fn in runs.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return times


def paired_ratio(numerator: list[float], denominator: list[float]) -> float:
    """Median of the per-round ratios of two aligned lists of times (drift cancels within a round)."""
    return statistics.median(a / b for a, b in zip(numerator, denominator))


def describe(name: str, seconds: list[float], unit: str = "ms", scale: float = 1e3) -> str:
    """``name: median X ms (min Y, max Z, n runs)``."""
    med, lo, hi = statistics.median(seconds), min(seconds), max(seconds)
    return (f"{name}: median {med * scale:.3f} {unit} (min {lo * scale:.3f}, max {hi * scale:.3f}, "
            f"{len(seconds)} runs)")


def key_values(**figures: float | str) -> str:
    """The last line: ``k=v`` pairs, floats with four significant digits."""
    parts = []
    for key, value in figures.items():
        parts.append(f"{key}={value:.4g}" if isinstance(value, float) else f"{key}={value}")
    return " ".join(parts)


def finish(**figures: float | str) -> None:
    """Print the load average once more (it moves during a run), then the ``key=value`` line last."""
    print(f"load average at the end: {load_average()}")
    sys.stdout.flush()
    print(key_values(**figures))


class PeakRSS:
    """Samples this process's resident memory in a thread; reports the peak above the start."""

    def __init__(self, period: float = 0.002):
        self.period, self.peak, self.start = period, 0, 0
        self._stop = threading.Event()

    @staticmethod
    def rss() -> int:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

    def __enter__(self):
        self.start = self.peak = self.rss()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, self.rss())
            time.sleep(self.period)

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, self.rss())

    @property
    def above_start_mb(self) -> float:
        return (self.peak - self.start) / 2**20


class Quiet:
    """Silence file descriptors 1 and 2 (output printed by native code included)."""

    def __enter__(self):
        sys.stdout.flush()
        sys.stderr.flush()
        self._saved = [os.dup(1), os.dup(2)]
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        os.close(devnull)
        return self

    def __exit__(self, *exc) -> None:
        for fd, saved in zip((1, 2), self._saved):
            os.dup2(saved, fd)
            os.close(saved)
