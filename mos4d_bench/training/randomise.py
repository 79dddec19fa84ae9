"""Domain randomisation for the trainers (4DMOS, lmnet): sensors, scan spacing and per-sample perturbations.

Every shipped model learned one sensor at one rate (the synthetic HDL-64E at 10 Hz), and the
sensor-shift table shows it. These options widen what a training run sees, each off unless set
(``--param KEY=VALUE``; a range is ``LO,HI`` or one value for a fixed magnitude):

- ``sensors``: the sensor profiles whose synthetic sequences the training items come from
  (``hdl64,hdl32,vlp16,os128``): the ``--data`` benchmark's domain and preset, another sensor;
  ``val_sensors`` adds validation sequences of those sensors (still simulated ones).
- ``spacings``: seconds between the scans a sample stacks or compares (``0.1,0.2,0.5``: 10 Hz down
  to 2 Hz); a sample takes one of those its sequence's scan period reaches, uniformly (a repeated
  value weighs more). In seconds, not scans: the synthetic HDL-32E runs at 20 Hz.
- ``remission_gain``, ``remission_offset``: ``clip(gain * remission + offset, 0, 1)``.
- ``range_noise``: the standard deviation (m) of Gaussian noise added to each point's range,
  along its ray.
- ``point_dropout``: the share of points dropped, each point independently.
- ``pose_jitter_deg``, ``pose_jitter_m``: the standard deviation of a small rotation (per axis)
  and translation (per axis) applied to each past scan's pose, so that static structure no
  longer lines up exactly (odometry error).

A sample draws each magnitude uniformly from its range, then its per-point and per-scan noise,
all from the loop's per-batch generator (:mod:`mos4d_bench.training.sittings`), so a resumed run
draws what an uninterrupted one does. Validation is never randomised.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

RANGES = ("remission_gain", "remission_offset", "range_noise", "point_dropout", "pose_jitter_deg", "pose_jitter_m")
KEYS = ("sensors", "val_sensors", "spacings", *RANGES)
# What each range means, for the model card.
MEANING = {
    "remission_gain": "remission' = clip(gain * remission + offset, 0, 1); gain per sample",
    "remission_offset": "the offset of remission' = clip(gain * remission + offset, 0, 1); per sample",
    "range_noise": "std (m) of Gaussian noise on each point's range, along its ray; std per sample, noise per point",
    "point_dropout": "share of points dropped; share per sample, each point dropped independently",
    "pose_jitter_deg": "std (deg) of a rotation about each axis of each past scan's pose; std per sample",
    "pose_jitter_m": "std (m) of a translation along each axis of each past scan's pose; std per sample",
}


def _items(value: Any) -> list[str]:
    """A list option: a list, ``"a,b"`` (brackets allowed, as a list's text) or one value."""
    if isinstance(value, (list, tuple)):
        return [str(v).strip() for v in value]
    return [v.strip(" '\"") for v in str(value).strip("[]()").split(",") if v.strip(" '\"")]


def _range(key: str, value: Any) -> tuple[float, float]:
    numbers = [float(v) for v in _items(value)]
    if len(numbers) == 1:
        numbers *= 2
    if len(numbers) != 2 or not numbers[0] <= numbers[1]:
        raise ValueError(f"{key} is LO,HI with LO <= HI or one value, got {value!r}")
    lo, hi = numbers
    if key == "point_dropout" and not 0.0 <= lo <= hi < 1.0:
        raise ValueError(f"point_dropout is a share in [0, 1), got {value!r}")
    if key not in ("remission_offset",) and lo < 0.0:
        raise ValueError(f"{key} must not be negative, got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class Randomisation:
    """The randomisation options of a run (all off by default)."""

    sensors: tuple[str, ...] = ()
    val_sensors: tuple[str, ...] = ()
    spacings: tuple[float, ...] = ()
    remission_gain: tuple[float, float] | None = None
    remission_offset: tuple[float, float] | None = None
    range_noise: tuple[float, float] | None = None
    point_dropout: tuple[float, float] | None = None
    pose_jitter_deg: tuple[float, float] | None = None
    pose_jitter_m: tuple[float, float] | None = None

    @classmethod
    def of(cls, params: Mapping[str, Any]) -> Randomisation:
        """The options among a trainer's ``--param`` values (other keys are the trainer's own)."""
        from mos4d_bench.sim.sensor import PROFILES

        given = {k: params[k] for k in KEYS if params.get(k) not in (None, "", "none")}
        out: dict[str, Any] = {}
        for key in ("sensors", "val_sensors"):
            if key in given:
                names = tuple(_items(given[key]))
                unknown = [s for s in names if s not in PROFILES]
                if unknown or not names:
                    raise ValueError(f"{key}: unknown sensor profile(s) {unknown}; known: {', '.join(PROFILES)}")
                out[key] = names
        if "spacings" in given:
            out["spacings"] = tuple(float(v) for v in _items(given["spacings"]))
            if not out["spacings"] or min(out["spacings"]) <= 0:
                raise ValueError(f"spacings are positive seconds, got {given['spacings']!r}")
        out |= {k: _range(k, given[k]) for k in RANGES if k in given}
        return cls(**out)

    @property
    def on(self) -> bool:
        return any(getattr(self, f.name) for f in fields(self))

    @property
    def perturbs(self) -> bool:
        """Whether a sample's points or poses change (beyond which scans it takes)."""
        return any(getattr(self, k) is not None for k in RANGES)

    def draw(self, rng: np.random.Generator) -> Draw:
        """One sample's magnitudes, each uniform in its range (options left off draw nothing)."""
        def uniform(r: tuple[float, float] | None, default: float) -> float:
            return default if r is None else (r[0] if r[0] == r[1] else float(rng.uniform(*r)))

        return Draw(uniform(self.remission_gain, 1.0), uniform(self.remission_offset, 0.0),
                    uniform(self.range_noise, 0.0), uniform(self.point_dropout, 0.0),
                    math.radians(uniform(self.pose_jitter_deg, 0.0)), uniform(self.pose_jitter_m, 0.0))

    def spacing(self, period: float, rng: np.random.Generator, fits: Any = None) -> int:
        """A sample's gap in scans: one of ``spacings`` its scan ``period`` reaches (and ``fits(gap)``)."""
        gaps = reachable_gaps(self.spacings, period)
        if fits is not None:
            gaps = [g for g in gaps if fits(g)]
        if not gaps:
            raise ValueError(f"none of the spacings {list(self.spacings)} s fits a sequence of period {period:.3f} s")
        return gaps[int(rng.integers(len(gaps)))]

    def record(self, roots: dict[str, list[str]] | None = None, **notes: Any) -> dict[str, Any]:
        """The model card's ``randomisation`` block: what was drawn, from what, per sample."""
        block: dict[str, Any] = {"draws": "per sample, from the loop's generator of (seed, epoch, batch); "
                                          "validation is not randomised"}
        if self.sensors:
            block["sensors"] = {"train": list(self.sensors), "roots": roots or {},
                                "draw": "the training items of every sensor's sequences, pooled"}
        if self.val_sensors:
            block["val_sensors"] = list(self.val_sensors)
        if self.spacings:
            block["spacings_s"] = {"set": list(self.spacings),
                                   "draw": "uniform over the set's values (a repeated one weighs more) that the "
                                           "sequence's scan period reaches (a multiple within 10 %) and the sample's "
                                           "scans fit"}
        for key in RANGES:
            value = getattr(self, key)
            if value is not None:
                block[key] = {"range": list(value), "draw": "uniform" if value[0] < value[1] else "fixed",
                              "means": MEANING[key]}
        return block | notes


def reachable_gaps(spacings: tuple[float, ...], period: float) -> list[int]:
    """Gaps in scans for each spacing that a sequence of ``period`` reaches (repeats kept: they weigh)."""
    gaps = []
    for s in spacings:
        gap = round(s / period)
        if gap >= 1 and abs(gap * period - s) <= 0.1 * s:
            gaps.append(gap)
    return gaps


@dataclass(frozen=True)
class Draw:
    """One sample's magnitudes; the identity when every option is off."""

    gain: float = 1.0
    offset: float = 0.0
    noise_m: float = 0.0
    dropout: float = 0.0
    jitter_rad: float = 0.0
    jitter_m: float = 0.0

    def points(self, xyz: np.ndarray, rng: np.random.Generator, remission: np.ndarray | None = None
               ) -> tuple[np.ndarray | None, np.ndarray, np.ndarray | None]:
        """(kept mask or None for all, perturbed xyz, perturbed remission) of one scan's sensor-frame points.

        Dropout first, then range noise; the input arrays are returned as they are when neither is drawn.
        """
        keep = rng.random(len(xyz)) >= self.dropout if self.dropout > 0 else None
        out = xyz if keep is None else np.ascontiguousarray(xyz[keep], dtype=np.float32)
        if self.noise_m > 0:
            out = np.array(out, dtype=np.float32)  # a copy: the caller's (cached) points stay as they are
            r = np.linalg.norm(out, axis=1)
            noisy = np.maximum(r + rng.normal(0.0, self.noise_m, len(r)).astype(np.float32), 1e-3)
            out *= (noisy / np.maximum(r, 1e-6))[:, None].astype(np.float32)
        if remission is not None:
            remission = remission if keep is None else remission[keep]
            if (self.gain, self.offset) != (1.0, 0.0):
                remission = np.clip(self.gain * remission + self.offset, 0.0, 1.0).astype(np.float32)
        return keep, out, remission

    def pose(self, pose: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """``pose`` moved by a small rigid motion in its own (sensor) frame: a past scan's odometry error."""
        if self.jitter_rad == 0 and self.jitter_m == 0:
            return pose
        delta = np.eye(4)
        delta[:3, :3] = rotation(rng.normal(0.0, self.jitter_rad, 3)) if self.jitter_rad > 0 else np.eye(3)
        delta[:3, 3] = rng.normal(0.0, self.jitter_m, 3) if self.jitter_m > 0 else 0.0
        return np.asarray(pose, np.float64) @ delta


def rotation(vector: np.ndarray) -> np.ndarray:
    """The rotation matrix of a rotation vector (Rodrigues)."""
    angle = float(np.linalg.norm(vector))
    if angle < 1e-12:
        return np.eye(3)
    k = np.asarray(vector, np.float64) / angle
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * cross + (1 - math.cos(angle)) * cross @ cross


def sensor_root(data: str | Path, format: str, sensor: str) -> str:
    """The synthetic benchmark ``data`` names, seen by another ``sensor`` (``tiny-park`` -> ``tiny-park-vlp16``)."""
    from mos4d_bench.datasets.synthetic import parse_name

    parsed = parse_name(str(data)) if format == "synthetic" and not (Path(data) / "sequences").is_dir() else None
    if parsed is None:
        raise ValueError(f"sensors/val_sensors need --format synthetic and --data naming a synthetic benchmark "
                         f"(default, urban, tiny-park, ...), not {str(data)!r}: each sensor's sequences are simulated")
    preset, domain, _ = parsed
    return f"{'tiny-' if preset == 'tiny' else ''}{domain}-{sensor}"


def open_sensors(config: Any, sensors: tuple[str, ...], sequences: list[str]) -> tuple[list[Any], dict[str, list]]:
    """The ``sequences`` of every sensor's synthetic benchmark, and per sensor its root and folders."""
    opened, roots = [], {}
    for sensor in sensors:
        root = sensor_root(config.data, config.format, sensor)
        seqs = [replace(config, data=Path(root)).open(s) for s in sequences]
        opened += seqs
        roots[sensor] = [root, *sorted({str(s.provenance.get("root", "")) for s in seqs})]
    return opened, roots


def open_domains(config: Any, dr: Randomisation) -> tuple[list[Any], list[Any], dict[str, list]]:
    """(train, validation, roots) sequences of a randomised run: the training sequences of every sensor in
    ``dr.sensors`` (else the run's own data), the run's validation sequences plus those of ``dr.val_sensors``."""
    roots: dict[str, list] = {}
    if dr.sensors:
        train, roots = open_sensors(config, dr.sensors, config.train)
    else:
        train = [config.open(s) for s in config.train]
    val = [config.open(s) for s in config.val]
    if dr.val_sensors:
        val += open_sensors(config, dr.val_sensors, config.val)[0]
    return train, val, roots
