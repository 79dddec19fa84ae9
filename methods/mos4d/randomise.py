"""Domain-randomised 4DMOS training windows: several sensors, scan spacings, perturbed points and poses.

The options are :mod:`mos4d_bench.training.randomise`'s; here is how 4DMOS applies them:

- ``sensors``: the training windows come from each sensor's synthetic sequences, pooled
  (``samples_per_epoch`` windows drawn from all of them each epoch); ``val_sensors`` adds those
  sensors' validation sequences to the validation windows (``val_windows`` over them all).
- ``spacings``: a window's N scans are ``gap = spacing / scan period`` scans apart. The time
  input stays what the method feeds at inference (``window.py``): ``t`` is the scan's position in
  the window (0, -1, ...), whatever the spacing; that is what a model with ``dt`` = 0.1 s sees on
  a 2 Hz sequence, where its window's scans are 0.5 s apart.
- ``range_noise``, ``point_dropout``: each scan's range-cropped points, in its sensor frame, before the
  window is stacked; ``pose_jitter_*``: each past scan's pose (the current scan is the frame).
- remission: 4DMOS feeds no remission (every point carries the feature 0.5), so its options are
  refused rather than silently doing nothing.

The window is stacked by the method's own :class:`ScanBuffer`, as :func:`loader.window_sample`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mos4d_bench.methods.mos4d.loader import ScanCache, window_sample
from mos4d_bench.methods.mos4d.window import ScanBuffer, WindowScan
from mos4d_bench.training.randomise import Draw, Randomisation, open_domains, reachable_gaps


def randomisation(params: dict[str, Any], poses: bool) -> Randomisation:
    """The run's options, refusing those 4DMOS cannot apply."""
    dr = Randomisation.of(params)
    if dr.remission_gain or dr.remission_offset:
        raise ValueError("mos4d: remission_gain/remission_offset change nothing: 4DMOS feeds no remission "
                         "(every point's feature is 0.5)")
    if (dr.pose_jitter_deg or dr.pose_jitter_m) and not poses:
        raise ValueError("mos4d: pose_jitter needs poses=true (without poses no pose moves a scan)")
    return dr


def randomised_window(seq: Any, end: int, n_scans: int, gap: int, max_range: float, poses: bool, cache: ScanCache,
                      draw: Draw, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(P, 4) xyzt and (P,) labels of the window ending at ``end`` with scans ``gap`` apart, perturbed by ``draw``."""
    buffer = ScanBuffer(n_scans, 1, use_poses=poses, max_range=max_range)
    labels = []
    for i in [end - k * gap for k in range(n_scans)][::-1]:
        member, member_labels = cache.get(seq, i, max_range)
        keep, kept, _ = draw.points(member.kept, rng)
        pose = member.pose if i == end else draw.pose(member.pose, rng)
        buffer.scans.append(WindowScan(i, kept, pose, member.keep if keep is None else keep, kept))
        labels.append(member_labels if keep is None else member_labels[keep])
    return buffer.window().points, np.concatenate(labels)


class DomainWindows:
    """The training and validation windows of a randomised run, and how a training window is drawn."""

    def __init__(self, config: Any, p: dict[str, Any], dr: Randomisation) -> None:
        self.dr, self.p = dr, p
        self.n, self.dt = int(p["n_scans"]), float(p["dt"])
        self.train, self.val, self.roots = open_domains(config, dr)
        self.train_ends = [(k, i) for k, seq in enumerate(self.train)
                           for i in range((self.n - 1) * self.min_gap(seq), len(seq))]
        val_ends = [(k, i) for k, seq in enumerate(self.val) for i in range((self.n - 1) * self.skip(seq), len(seq))]
        chosen = np.random.default_rng(12345).choice(len(val_ends), min(int(p["val_windows"]), len(val_ends)),
                                                     replace=False)  # the trainer's own rule
        self.val_ends = [val_ends[j] for j in sorted(chosen)]

    def skip(self, seq: Any) -> int:
        """Scans between a window's scans at ``dt`` (validation, and training without ``spacings``)."""
        return max(1, round(self.dt / seq.scan_period))

    def min_gap(self, seq: Any) -> int:
        if not self.dr.spacings:
            return self.skip(seq)
        gaps = reachable_gaps(self.dr.spacings, seq.scan_period)
        if not gaps:
            raise ValueError(f"mos4d: no spacing of {list(self.dr.spacings)} s is a multiple of sequence "
                             f"{seq.name}'s scan period {seq.scan_period:.3f} s")
        return min(gaps)

    def window(self, seq: Any, end: int, cache: ScanCache) -> tuple[np.ndarray, np.ndarray]:
        """An unperturbed window at ``dt`` (validation)."""
        return window_sample(seq, end, self.n, self.skip(seq), float(self.p["max_range"]), self.p["poses"], cache)

    def sample(self, item: int, rng: np.random.Generator, cache: ScanCache) -> tuple[np.ndarray, np.ndarray]:
        """Training item ``item``'s window: its spacing, then its perturbations, drawn from ``rng``."""
        k, end = self.train_ends[item]
        seq = self.train[k]
        gap = (self.dr.spacing(seq.scan_period, rng, fits=lambda g: (self.n - 1) * g <= end)
               if self.dr.spacings else self.skip(seq))
        draw = self.dr.draw(rng)
        return randomised_window(seq, end, self.n, gap, float(self.p["max_range"]), self.p["poses"], cache, draw, rng)

    def record(self) -> dict[str, Any]:
        return self.dr.record(self.roots, time_input="t = the scan's position in the window (0, -1, ...), as the "
                                                     "method feeds it at inference, whatever the spacing",
                              validation=f"{len(self.val_ends)} windows at dt = {self.dt} s of "
                                         f"{len(self.val)} unperturbed simulated sequences")
