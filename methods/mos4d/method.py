"""``mos4d``: 4DMOS behind the step API — a receding window of N scans, one forward pass of
the sparse 4D MinkUNet14 per step, and per-point fusion of the N predictions each scan gets.

CLI: ``mos4d:n_scans=10,dt=0.1,prior=0.25,weights=PATH``. The current scan's score is the
network's output for it (online); the N-1 older scans of the window get revisions, fused by
the binary Bayes filter (``strategy=bayes``), or the newest prediction (``latest``: no
filter), none (``online``), or one prediction per non-overlapping window (``window``: the
paper's baseline strategy). ``poses=false`` stacks past scans without moving them into the
current frame (ablation [D]).

Settings come from the weights: a parameter the user leaves out takes the value stored with
the weights (``methods/mos4d/settings.py``: this project's files, the 4DMOS release's
Lightning checkpoints), else the paper's. ``params()`` records each value and
``param_sources()`` where it came from.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mos4d_bench.method import Method, SequenceInfo, parse_value
from mos4d_bench.methods.mos4d.fusion import BayesFilter, sigmoid
from mos4d_bench.methods.mos4d.network import MinkUNet14, voxelize
from mos4d_bench.methods.mos4d.settings import PAPER, TRAINED, Mos4dWeights, read_weights
from mos4d_bench.methods.mos4d.window import ScanBuffer
from mos4d_bench.types import StepOutput
from mos4d_bench.weights import WeightsNotFoundError, resolve_settings, shipped_names, shipped_weights

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
# Table I's model (mos4d-urban-dr in suites/common/models-synthetic-v2.toml, the domain-randomised
# successor of mos4d-urban-long under docs/methods.md's rule): a plain `mos4d` is its row.
DEFAULT_WEIGHTS = WEIGHTS_DIR / "mos4d_urban_dr" / "mos4d_urban_dr.pt"
TRAIN_HINT = "mos4d-bench train mos4d --data ROOT --out DIR (see methods/mos4d/weights/README.md)"


def load_weights(path: str | Path) -> Mos4dWeights:
    """Read a weights file (any format :func:`read_weights` knows) or a shipped model by name, naming the
    shipped ones and the train command when it is missing."""
    try:
        return read_weights(shipped_weights(path, WEIGHTS_DIR))
    except WeightsNotFoundError:
        raise WeightsNotFoundError(f"mos4d: weights {path} not found (shipped: "
                                   f"{', '.join(shipped_names(WEIGHTS_DIR))}); or train them with "
                                   f"`{TRAIN_HINT}`") from None


def load_model(path: str | Path, device: str = "cpu") -> tuple[MinkUNet14, dict[str, Any]]:
    """A network and the settings stored with it, from a weights file."""
    weights = load_weights(path)
    return weights.model(device), weights.settings


def moving_logit(logits: torch.Tensor) -> torch.Tensor:
    """``logit(p_moving)`` of the two-class softmax over (static, moving), unlabeled masked."""
    return logits[:, 2] - logits[:, 1]


def as_bool(value: Any) -> bool:
    parsed = parse_value(value) if isinstance(value, str) else value
    if not isinstance(parsed, bool) and parsed not in (0, 1):
        raise ValueError(f"expected true or false, got {value!r}")
    return bool(parsed)


class Mos4dMethod(Method):
    """4DMOS (Mersch et al., RA-L 2022).

    Every setting left as None takes the value stored with the weights, else the paper's
    (in brackets).

    Args:
        n_scans: N, scans per window [10].
        dt: seconds between the window's scans [0.1] (0.2, 0.3 in the paper's ablations).
        prior: p0 of the Bayes filter [0.25].
        weights: a weights file: ``mos4d-bench train mos4d``'s, a 4DMOS release ``.ckpt`` or a
            bare MinkUNet14 state dict (default: the shipped ``mos4d_urban.pt``).
        strategy: ``bayes`` | ``latest`` | ``online`` | ``window`` [bayes].
        poses: move past scans into the current frame with the poses [true] (false: ablation [D]).
        min_range, max_range: points outside are not fed to the network and score 0 [0, 50 m].
        voxel_size: metres per voxel [0.1]; fixed by the weights.
        strict: refuse user values of N, dt or the voxel size that contradict the weights.
        scan_period: the sequence's scan period the window is planned for (checked at reset).
        device: torch device.
        threads: torch intra-op threads (None: torch's default).
        cache: a folder for the network's per-step logits. The prior and the strategy only
            change the fusion, so a prior sweep computes the network once per window
            configuration and re-fuses from the cache (results are identical).
    """

    name = "mos4d"
    trainer = "mos4d_bench.methods.mos4d.train:train"

    def __init__(self, n_scans: int | None = None, dt: float | None = None, prior: float | None = None,
                 weights: str | None = None, strategy: str | None = None, poses: bool | None = None,
                 min_range: float | None = None, max_range: float | None = None, voxel_size: float | None = None,
                 strict: bool = True, scan_period: float = 0.1, device: str = "cpu", threads: int | None = None,
                 cache: str | None = None) -> None:
        self.weights = shipped_weights(weights, WEIGHTS_DIR) if weights else str(DEFAULT_WEIGHTS)
        self.loaded = load_weights(self.weights)
        self.strict = as_bool(strict)
        user = {"n_scans": n_scans, "dt": dt, "voxel_size": voxel_size, "prior": prior, "strategy": strategy,
                "poses": poses, "min_range": min_range, "max_range": max_range}
        values, sources = resolve_settings(PAPER, user, self.loaded.settings, binding=TRAINED,
                                           strict=self.strict, file=self.weights)
        self.sources = {**sources, "weights": "user" if weights else "default",
                        "strict": "user" if strict is not True else "default",
                        "weights_format": "weights", "weights_sha256": "weights"}
        self.n_scans = int(values["n_scans"])
        self.dt = float(values["dt"])
        self.prior = float(values["prior"])
        self.voxel_size = float(values["voxel_size"])
        self.strategy = str(values["strategy"])
        self.poses = as_bool(values["poses"])
        self.min_range, self.max_range = float(values["min_range"]), float(values["max_range"])
        self.scan_period = float(scan_period)
        self.device = device
        self.skip = max(1, round(self.dt / self.scan_period))
        self.horizon = 0 if self.strategy == "online" else (self.n_scans - 1) * self.skip
        # A window reaches (n_scans - 1) * skip scans back; a scan's belief gathers windows from itself on.
        self.context = (self.n_scans - 1) * self.skip
        self.needs_poses = self.poses
        self.filter = BayesFilter(self.prior, self.strategy)  # validates prior and strategy
        if threads:
            torch.set_num_threads(int(threads))
        self.threads = threads
        self.model: MinkUNet14 | None = None
        self.buffer = ScanBuffer(self.n_scans, self.skip, self.poses, self.min_range, self.max_range)
        self.timing: dict[str, float] = {}
        self.cache = Path(cache) if cache else None
        self._cache_dir: Path | None = None

    @classmethod
    def available(cls) -> bool:
        return DEFAULT_WEIGHTS.is_file()

    @classmethod
    def shipped(cls) -> list[str]:
        return shipped_names(WEIGHTS_DIR)

    def replay_from(self, position: int) -> int:
        """``window`` revises once per period of steps counted from reset: a replay must keep that phase, and
        start early enough for the scan's own (online) window."""
        start = super().replay_from(position)
        if self.strategy == "window":
            period = (self.n_scans - 1) * self.skip + 1
            return start - start % period
        return start

    def params(self) -> dict[str, Any]:
        return {"n_scans": self.n_scans, "dt": self.dt, "prior": self.prior, "weights": self.weights,
                "strategy": self.strategy, "poses": self.poses, "min_range": self.min_range,
                "max_range": self.max_range, "voxel_size": self.voxel_size, "device": self.device,
                "cache": str(self.cache) if self.cache else None, "strict": self.strict,
                "weights_format": self.loaded.format, "weights_sha256": self.loaded.sha256}

    def param_sources(self) -> dict[str, str]:
        """Where each setting came from: ``user``, ``weights`` or ``default`` (the paper's)."""
        return dict(self.sources)

    def _load(self) -> MinkUNet14:
        if self.model is None:
            self.model = self.loaded.model(self.device)
        return self.model

    def reset(self, info: SequenceInfo) -> None:
        self._load()
        if abs(info.scan_period - self.scan_period) > 0.1 * self.scan_period and self.skip > 1:
            raise ValueError(f"mos4d: sequence {info.name} has a scan period of {info.scan_period:.3f} s, but the "
                             f"window was planned for {self.scan_period} s; pass scan_period={info.scan_period:.3f}")
        spacing = info.scan_period * self.skip
        if abs(spacing - self.dt) > 0.1 * self.dt:  # e.g. 2 Hz keyframes: the window spans 5x the time it learned
            warnings.warn(f"mos4d: sequence {info.name}'s scans are {info.scan_period:.3f} s apart, so the window's "
                          f"scans are {spacing:.3f} s apart, not the dt = {self.dt} s of its weights", stacklevel=2)
        self.buffer.clear()
        self.filter.clear()
        self._step = 0
        if self.cache is not None:
            self._cache_dir = self.cache / self._cache_key(info)
            self._cache_dir.mkdir(parents=True, exist_ok=True)

    def _cache_key(self, info: SequenceInfo) -> str:
        """Everything the network's output depends on: weights, window, ranges, the sequence."""
        import hashlib
        import json

        digest = self.loaded.sha256
        prov = info.provenance
        facts = {"weights": digest, "n_scans": self.n_scans, "skip": self.skip, "poses": self.poses,
                 "range": [self.min_range, self.max_range], "voxel": self.voxel_size,
                 "data": [prov.get("format"), prov.get("root"), prov.get("sequence"), prov.get("frames")]}
        source = prov.get("pose_source")
        if isinstance(source, dict) and source.get("source", "file") != "file":  # other poses, other windows
            from mos4d_bench.datasets.poses import describe

            facts["pose_source"] = describe(source)
        return hashlib.sha1(json.dumps(facts, sort_keys=True, default=str).encode()).hexdigest()[:16]

    def _cached_predict(self, index: int, window_points: np.ndarray) -> np.ndarray:
        if self._cache_dir is None:
            return self.predict(window_points)
        path = self._cache_dir / f"{index:06d}.npy"
        if path.is_file():
            cached = np.load(path)
            if len(cached) == len(window_points):
                return cached
        logit_all = self.predict(window_points)
        tmp = path.with_suffix(".tmp.npy")
        np.save(tmp, logit_all)
        tmp.replace(path)  # atomic: parallel cells may share the cache
        return logit_all

    @torch.inference_mode()
    def predict(self, window_points: np.ndarray) -> np.ndarray:
        """Moving logits ``logit(xi)`` for every point of a stacked window."""
        if len(window_points) == 0:
            return np.zeros(0, np.float32)
        model = self._load()
        tensor, inverse = voxelize(torch.from_numpy(window_points), self.voxel_size, model.conv0p1s1.in_channels,
                                   self.device)
        # the moving logit per voxel, then per point: one value gathered per point instead of three
        return moving_logit(model(tensor).features)[inverse].float().cpu().numpy()

    def step(self, observation: dict[str, Any]) -> StepOutput:
        t0 = time.perf_counter()
        points = np.asarray(observation["points"], dtype=np.float32)[:, :3]
        index = int(observation["scan_index"])
        self.buffer.push(index, points, np.asarray(observation["pose"], dtype=np.float64))
        window = self.buffer.window()
        t1 = time.perf_counter()
        logit_all = self._cached_predict(index, window.points)
        t2 = time.perf_counter()

        revisions: dict[int, np.ndarray] = {}
        full = {}
        for member, rows in zip(window.members, window.slices):
            scan_logit = np.full(len(member.points), -np.inf, dtype=np.float32)  # outside range: static
            scan_logit[member.keep] = logit_all[rows]
            full[member.index] = scan_logit
        current = window.members[-1]
        scores = sigmoid(full[current.index])
        if self.strategy in ("bayes", "latest"):
            for member in window.members:
                self.filter.update(member.index, full[member.index])
                if member is not current:
                    revisions[member.index] = self.filter.probability(member.index)
            self._forget()
        elif (self.strategy == "window" and len(window.members) == self.n_scans
              and self._step % ((self.n_scans - 1) * self.skip + 1) == (self.n_scans - 1) * self.skip):
            # Non-overlapping windows: each window's scans take its one prediction.
            revisions = {m.index: sigmoid(full[m.index]) for m in window.members if m is not current}
        self._step += 1
        t3 = time.perf_counter()
        self.timing = {"preprocess_ms": (t1 - t0) * 1e3, "network_ms": (t2 - t1) * 1e3, "fusion_ms": (t3 - t2) * 1e3,
                       "voxels_in": len(window.points)}
        return StepOutput(scores=scores, revisions=revisions)

    def _forget(self) -> None:
        """Drop beliefs of scans that left the buffer: no window can reach them any more."""
        alive = {s.index for s in self.buffer.scans}
        for old in [i for i in self.filter.beliefs if i not in alive]:
            self.filter.drop(old)
