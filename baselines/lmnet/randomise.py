"""Domain-randomised lmnet training inputs, computed per sample from the points as the method computes them.

The options are :mod:`mos4d_bench.training.randomise`'s. lmnet trains on cached range images and
residuals, but a perturbed point, a jittered pose or another spacing changes the residuals, so a
randomised run builds each training sample from its scans with the method's own
:class:`ResidualHistory` (in the loop's worker, one batch ahead), stored as the cache stores it
(float16), then cropped and mirrored as :func:`load_batch` does. Validation keeps the caches.

- ``sensors``: items come from each sensor's synthetic sequences, each projected with its own
  sensor's geometry (``RangeProjection.for_sensor`` from the sequence's sensor and ``meta.json``),
  as the method projects a sequence at inference (the weights fix no geometry: a VLP-16 sequence
  becomes 16 rows). A batch holding several geometries runs one forward pass per geometry and
  averages the loss over all their labelled pixels. ``val_sensors`` adds those sensors'
  validation sequences (cached) to the pixel validation.
- ``spacings``: residual ``j`` compares the scan with the one ``(j + 1) * gap`` scans before,
  ``gap = spacing / scan period``, as the method's residuals compare consecutive scans of a
  slower sequence; scans before the sequence's start give zero residuals, as there.
- ``remission_gain``/``remission_offset``: the current scan's remission (a past scan's only
  enters through its ranges); ``range_noise``/``point_dropout``: every scan's points; ``pose_jitter_*``:
  every past scan's pose.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from mos4d_bench.baselines.range_image.data import CachedSequence, load_batch, normalisation
from mos4d_bench.baselines.range_image.projection import RangeProjection
from mos4d_bench.baselines.range_image.residuals import Normalisation, ResidualHistory, base_channels
from mos4d_bench.training.randomise import Randomisation, open_domains, reachable_gaps

GEOMETRY = ("H", "W", "fov_up", "fov_down")
STATS_SCANS = 64  # evenly spaced training scans for the normalisation and pos_weight=auto


def sensor_of(seq: Any) -> str | None:
    meta = seq.provenance.get("meta") or {}
    return meta.get("sensor") or meta.get("sensor_profile")


def pixel_labels(proj: Any, labels: np.ndarray) -> np.ndarray:
    """(H, W) int8 labels of the pixels the network is fed, -1 elsewhere (as the cache writes them)."""
    out = np.full(proj.index.shape, -1, dtype=np.int8)
    out[proj.mask] = labels[proj.index[proj.mask]]
    return out


class DomainInputs:
    """The sequences, projections and items of a randomised lmnet run, and one sample's inputs."""

    def __init__(self, config: Any, opts: dict[str, Any], dr: Randomisation) -> None:
        self.dr, self.n_res = dr, int(opts["n_residuals"])
        self.ranges = (float(opts["min_range"]), float(opts["max_range"]))
        overrides = {k: opts[k] for k in GEOMETRY}
        if dr.sensors and any(v is not None for v in overrides.values()):
            raise ValueError("lmnet: sensors and H/W/fov_up/fov_down exclude each other: each sensor is projected "
                             "with its own geometry, as the method does at inference")
        self.train, self.val, self.roots = open_domains(config, dr)

        def projection(seq: Any) -> RangeProjection:
            return RangeProjection.for_sensor(sensor_of(seq), seq.provenance.get("meta"),
                                              convention=opts["convention"], **overrides)

        self.train_projections = [projection(s) for s in self.train]
        self.val_projections = [projection(s) for s in self.val]
        self.items = [(k, i) for k, seq in enumerate(self.train) for i in range(0, len(seq), int(opts["stride"]))]
        for seq in self.train:
            if dr.spacings and not reachable_gaps(dr.spacings, seq.scan_period):
                raise ValueError(f"lmnet: no spacing of {list(dr.spacings)} s is a multiple of sequence "
                                 f"{seq.name}'s scan period {seq.scan_period:.3f} s")

    @property
    def base(self) -> RangeProjection:
        """The geometry the weights' config records: the ``--data`` validation sequences' (as before)."""
        return self.val_projections[0]

    def inputs(self, item: int, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(5 + N, H, W) float16 raw inputs and (H, W) int8 labels of training item ``item``; with ``rng``,
        randomised (spacing, magnitudes, then each past scan oldest first, then the current one)."""
        k, i = self.items[item]
        seq, proj = self.train[k], self.train_projections[k]
        gap = self.dr.spacing(seq.scan_period, rng) if rng is not None and self.dr.spacings else 1
        draw = self.dr.draw(rng) if rng is not None else None
        history = ResidualHistory(proj, self.n_res, *self.ranges)
        for t in [i - j * gap for j in range(self.n_res, 0, -1)]:
            if t < 0:
                continue
            scan = seq[t]
            xyz, pose = scan.points.astype(np.float32), scan.pose
            if draw is not None:
                xyz, pose = draw.points(xyz, rng)[1], draw.pose(pose, rng)
            history.past.append((np.ascontiguousarray(xyz[:, :3]), np.asarray(pose, np.float64)))
        scan = seq[i]
        points, labels = scan.points4(), scan.labels
        if draw is not None:
            keep, xyz, remission = draw.points(points[:, :3], rng, points[:, 3])
            points = np.concatenate([xyz, remission[:, None]], axis=1)
            labels = labels if keep is None else labels[keep]
        projected, residuals = history.push(points, scan.pose)
        x = np.concatenate([base_channels(projected), residuals]).astype(np.float16)
        return x, pixel_labels(projected, labels)

    def batch(self, indices: np.ndarray, norm: Normalisation, crop: int, rng: np.random.Generator
              ) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """A batch as (inputs, labels) groups, one per image size; each sample randomised, then cropped and
        mirrored by :func:`load_batch` with the same generator."""
        groups: dict[tuple[int, int], list] = {}
        for j in indices:
            x, y = self.inputs(int(j), rng)
            one = CachedSequence("sample", x[None], y[None], [0])
            xb, yb = load_batch([one], [(0, 0)], norm, crop=crop, rng=rng)
            groups.setdefault(tuple(xb.shape[-2:]), []).append((xb, yb))
        return [(torch.cat([g[0] for g in group]), torch.cat([g[1] for g in group])) for group in groups.values()]

    def statistics(self, setting: Any) -> tuple[Normalisation, float]:
        """Normalisation and ``pos_weight`` (``auto``: sqrt(static / moving) pixels) of evenly spaced
        unperturbed training scans: the caches that give them in a plain run are not built here."""
        pick = sorted(set(np.linspace(0, len(self.items) - 1, min(STATS_SCANS, len(self.items))).round().astype(int)))
        caches, counts = [], np.zeros(3, np.int64)
        for j in pick:
            k, i = self.items[j]
            scan = self.train[k][i]
            projected = self.train_projections[k].project(scan.points4())
            y = pixel_labels(projected, scan.labels)
            caches.append(CachedSequence("stats", base_channels(projected)[None].astype(np.float16), y[None], [0]))
            counts += np.bincount(y.ravel().astype(np.int64) + 1, minlength=3)[:3]
        weight = float(np.sqrt(counts[1] / max(counts[2], 1))) if setting == "auto" else float(setting)
        return normalisation(caches, max_scans=len(caches)), weight

    def record(self, statistics: str) -> dict[str, Any]:
        geometries = {}
        for seq, proj in zip(self.train + self.val, self.train_projections + self.val_projections):
            geometries[sensor_of(seq) or "unknown"] = {k: getattr(proj, k) for k in GEOMETRY}
        return self.dr.record(self.roots, geometry=geometries, statistics=statistics,
                              time_input=f"residual j of {self.n_res} against the scan (j + 1) * gap before",
                              validation=f"pixel IoU on {len(self.val)} cached unperturbed simulated sequences")


def grouped_loss(model: torch.nn.Module, groups: list[tuple[torch.Tensor, torch.Tensor]], pos_weight: float,
                 bce: Any) -> torch.Tensor:
    """The mean ``bce`` over the labelled pixels of all groups (one forward pass per image size)."""
    if len(groups) == 1:
        x, y = groups[0]
        return bce(model(x), y, pos_weight)
    counts = [int((y >= 0).sum()) for _, y in groups]
    total = max(sum(counts), 1)
    return sum(bce(model(x), y, pos_weight) * (n / total) for (x, y), n in zip(groups, counts))
