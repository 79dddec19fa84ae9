"""``mapmos``: MapMOS behind the step API — the scan and a local map of past points in one 4D sparse
tensor, one forward pass of the one-channel MinkUNet14 per scan, a volumetric belief of mean
logits, and the scan's final labels read from the belief ``delay`` scans later (MapMOS'
``pipeline.py``: ``MapMOSPipeline._run_pipeline``).

CLI: ``mapmos:weights=FILE[,delay=10,map=true,belief=true,...]``. Per scan, in MapMOS' order:

1. the local map as it stands (points of earlier scans, each with its scan's index) and the scan,
   both moved into the frame of the sequence's first pose with the observation's poses and cropped
   to ``[min_range, max_range]`` from the sensor (``max_range <= 0``: no limit), go through the
   network (scan at t = 0, map at t = -1); the map then takes the scan as KISS-ICP does:
   ``map_min_range < r < map_max_range``, one point per ``map_voxel_size / 2`` voxel, at most
   ``map_points_per_voxel`` per ``map_voxel_size`` voxel, voxels ``map_max_range`` away erased;
2. the belief (``belief_voxel_size`` voxels) adds, per voxel, the mean logit of the scan's points
   and of the map points predicted moving (logit > 0) within ``belief_range``;
3. the scan's online scores are the belief of its points now (the paper's "without delay"); the
   scan ``delay - 1`` steps back takes the belief of its points now as its final revision (a scan's
   final labels use the ``delay`` scans from it on); far belief voxels are then erased.

Variants (the paper's ablation): ``map=false`` (scan only), ``belief=false`` (the network's scan
logits; online only), ``delay=1`` (no delay: final = online). Points outside the range score 0.
Settings a user leaves out come from the weights (``settings.py``), else the release's.
``timing`` holds the last step's parts (``map_ms``, ``network_ms``, ``belief_ms``) and
:meth:`latency_parts` their means since ``reset``, which the runner writes to ``summary.json`` as
``latency_parts_ms``.
"""

from __future__ import annotations

import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mos4d_bench.method import Method, SequenceInfo, parse_value
from mos4d_bench.methods.mapmos.network import predict
from mos4d_bench.methods.mapmos.settings import PAPER, TRAINED, MapmosWeights, read_weights
from mos4d_bench.methods.mapmos.voxelmap import BeliefMap, LocalMap, kiss_preprocess
from mos4d_bench.types import StepOutput
from mos4d_bench.weights import WeightsNotFoundError, resolve_settings, shipped_names, shipped_weights

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
DEFAULT_WEIGHTS = WEIGHTS_DIR / "mapmos_urban" / "mapmos_urban.pt"  # the zoo: a folder per model
TRAIN_HINT = "mos4d-bench train mapmos --data ROOT --out DIR"
PARTS = ("map_ms", "network_ms", "belief_ms")


def load_weights(path: str | Path) -> MapmosWeights:
    """A weights file, or a shipped model by name; a missing one names the shipped ones and the train command."""
    try:
        return read_weights(shipped_weights(path, WEIGHTS_DIR, (".pt", ".ckpt")))
    except WeightsNotFoundError:
        shipped = ", ".join(shipped_names(WEIGHTS_DIR)) or "none"
        raise WeightsNotFoundError(f"mapmos: weights {path} not found (shipped: {shipped}); pass weights=FILE (the "
                                   f"MapMOS release's mapmos.ckpt or a trained best.pt) or train them with "
                                   f"`{TRAIN_HINT}`") from None


def as_bool(value: Any) -> bool:
    parsed = parse_value(value) if isinstance(value, str) else value
    if not isinstance(parsed, bool) and parsed not in (0, 1):
        raise ValueError(f"expected true or false, got {value!r}")
    return bool(parsed)


def scores_of(values: np.ndarray) -> np.ndarray:
    """``sigmoid(values)`` as float32, moving (> 0.5) exactly where ``values > 0`` (MapMOS' ``to_label``)."""
    values = np.asarray(values, dtype=np.float64)
    with np.errstate(over="ignore"):
        out = (1.0 / (1.0 + np.exp(-values))).astype(np.float32)
    above = np.nextafter(np.float32(0.5), np.float32(1.0))
    out[values > 0] = np.maximum(out[values > 0], above)
    out[values <= 0] = np.minimum(out[values <= 0], np.float32(0.5))
    return out


def range_mask(r: np.ndarray, min_range: float, max_range: float) -> np.ndarray:
    """MapMOS' ``_preprocess``: ``r <= max_range`` (no limit when ``max_range <= 0``) and ``r >= min_range``."""
    mask = r <= max_range if max_range > 0 else np.ones(len(r), bool)
    return mask & (r >= min_range)


class MapMOSMethod(Method):
    """MapMOS (Mersch et al., RA-L 2023). Every setting left as None takes the value stored with the
    weights, else the release's (in brackets).

    Args:
        weights: a MapMOS release ``.ckpt``, a ``mos4d-bench train mapmos`` ``best.pt``, a bare state dict,
            or a shipped model's name.
        voxel_size: metres per network voxel [0.1]; fixed by the weights.
        delay: scans from a scan to its final labels, itself included [10]; 1: no delay.
        min_range, max_range: points fed to the network [0, 50 m]; max_range <= 0: no limit.
        belief_voxel_size, belief_range: the belief's voxels and extent [0.25 m, 150 m].
        map_voxel_size, map_points_per_voxel: the local map's voxels and their capacity [0.5 m, 20].
        map_min_range, map_max_range: scan points the map takes, and its extent [3 m, 100 m].
        map: feed the local map [true]; false: the scan alone.
        belief: fuse into the belief [true]; false: the network's scan logits are the output.
        strict: refuse a voxel size that contradicts the weights.
        device: torch device of the network.
        threads: torch intra-op threads (None: torch's default).
    """

    name = "mapmos"
    trainer = "mos4d_bench.methods.mapmos.train:train"

    def __init__(self, weights: str | None = None, voxel_size: float | None = None, delay: int | None = None,
                 min_range: float | None = None, max_range: float | None = None,
                 belief_voxel_size: float | None = None, belief_range: float | None = None,
                 map_voxel_size: float | None = None, map_points_per_voxel: int | None = None,
                 map_min_range: float | None = None, map_max_range: float | None = None,
                 map: bool | None = None, belief: bool | None = None, strict: bool = True, device: str = "cpu",
                 threads: int | None = None) -> None:
        self.weights = shipped_weights(weights, WEIGHTS_DIR, (".pt", ".ckpt")) if weights else str(DEFAULT_WEIGHTS)
        self.loaded = load_weights(self.weights)
        self.strict = as_bool(strict)
        user = {"voxel_size": voxel_size, "delay": delay, "min_range": min_range, "max_range": max_range,
                "belief_voxel_size": belief_voxel_size, "belief_range": belief_range,
                "map_voxel_size": map_voxel_size, "map_points_per_voxel": map_points_per_voxel,
                "map_min_range": map_min_range, "map_max_range": map_max_range, "map": map, "belief": belief}
        values, sources = resolve_settings(PAPER, user, self.loaded.settings, binding=TRAINED, strict=self.strict,
                                           file=self.weights)
        self.sources = {**sources, "weights": "user" if weights else "default",
                        "strict": "user" if strict is not True else "default",
                        "weights_format": "weights", "weights_sha256": "weights"}
        self.settings = {k: (as_bool(v) if k in ("map", "belief") else int(v) if k in ("delay", "map_points_per_voxel")
                             else float(v)) for k, v in values.items()}
        s = self.settings
        if s["delay"] < 1:
            raise ValueError(f"mapmos: delay must be >= 1 (1: no delay), got {s['delay']}")
        self.voxel_size, self.delay = s["voxel_size"], s["delay"]
        self.use_map, self.use_belief = s["map"], s["belief"]
        self.horizon = self.delay - 1 if self.use_belief else 0
        self.needs_poses = self.use_map or self.use_belief
        self.local_map = LocalMap(s["map_voxel_size"], s["map_max_range"], s["map_points_per_voxel"])
        self.belief = BeliefMap(s["belief_voxel_size"], s["belief_range"])
        self.device = device
        if threads:
            torch.set_num_threads(int(threads))
        self.threads = threads
        self.model: torch.nn.Module | None = None
        self.buffer: deque[tuple[int, np.ndarray, np.ndarray]] = deque()
        self.timing: dict[str, float] = {}
        self._totals = dict.fromkeys(PARTS, 0.0)
        self._steps = 0
        self._anchor: np.ndarray | None = None

    @classmethod
    def available(cls) -> tuple[bool, str]:
        if DEFAULT_WEIGHTS.is_file():
            return True, ""
        return False, f"no mapmos weights are shipped: pass weights=FILE or train them with `{TRAIN_HINT}`"

    @classmethod
    def shipped(cls) -> list[str]:
        return shipped_names(WEIGHTS_DIR)

    def params(self) -> dict[str, Any]:
        return {"weights": self.weights, **self.settings, "strict": self.strict, "device": self.device,
                "weights_format": self.loaded.format, "weights_sha256": self.loaded.sha256}

    def param_sources(self) -> dict[str, str]:
        """Where each setting came from: ``user``, ``weights`` or ``default`` (the release's)."""
        return dict(self.sources)

    def latency_parts(self) -> dict[str, float]:
        """Mean milliseconds per step of the map update, the network and the belief, since ``reset``."""
        return {k: v / max(self._steps, 1) for k, v in self._totals.items()}

    def _load(self) -> torch.nn.Module:
        if self.model is None:
            self.model = self.loaded.model(self.device)
        return self.model

    def reset(self, info: SequenceInfo) -> None:
        self._load()
        self.local_map.clear()
        self.belief.clear()
        self.buffer.clear()
        self._anchor = None
        self._steps = 0
        self._totals = dict.fromkeys(PARTS, 0.0)
        self.timing = {}

    def step(self, observation: dict[str, Any]) -> StepOutput:
        t0 = time.perf_counter()
        s = self.settings
        points = np.asarray(observation["points"])[:, :3].astype(np.float64)
        index = int(observation["scan_index"])
        position = self._steps  # MapMOS indexes scans by their position in the replay
        pose = np.asarray(observation["pose"], dtype=np.float64)
        if self._anchor is None:  # KISS-ICP's frame: the first scan's; keeps float32 coordinates small
            self._anchor = np.linalg.inv(pose)
        pose = self._anchor @ pose
        location = pose[:3, 3]
        if self.use_map:
            map_points, map_indices = self.local_map.points, self.local_map.timestamps
            sensor_points = kiss_preprocess(points, s["map_min_range"], s["map_max_range"], s["map_voxel_size"])
            self.local_map.update(sensor_points @ pose[:3, :3].T + location, location, position)
            map_keep = range_mask(np.linalg.norm(map_points - location, axis=1), s["min_range"], s["max_range"])
            map_in, map_indices = map_points[map_keep].astype(np.float32), map_indices[map_keep]
        else:
            map_in, map_indices = np.zeros((0, 3), np.float32), np.zeros(0, np.int64)
        t1 = time.perf_counter()
        world = points @ pose[:3, :3].T + location
        keep = range_mask(np.linalg.norm(world - location, axis=1), s["min_range"], s["max_range"])
        scan_in = world[keep].astype(np.float32)
        logit_scan, logit_map = predict(self._load(), torch.from_numpy(scan_in), torch.from_numpy(map_in),
                                        float(position), torch.from_numpy(map_indices.astype(np.float32)),
                                        self.voxel_size)
        logit_scan = logit_scan.numpy().astype(np.float64)
        logit_map = logit_map.numpy().astype(np.float64)  # on the CPU: the device has finished
        t2 = time.perf_counter()
        scores = np.zeros(len(points), np.float32)  # outside the range: static
        revisions: dict[int, np.ndarray] = {}
        if self.use_belief:
            scan64, map64 = scan_in.astype(np.float64), map_in.astype(np.float64)
            near_scan = range_mask(np.linalg.norm(scan64 - location, axis=1), 0.0, s["belief_range"])
            near_map = (logit_map > 0) & range_mask(np.linalg.norm(map64 - location, axis=1), 0.0, s["belief_range"])
            self.belief.update(np.vstack([scan64[near_scan], map64[near_map]]),
                               np.concatenate([logit_scan[near_scan], logit_map[near_map]]))
            scores[keep] = scores_of(self.belief.get(scan64))
            self.buffer.append((index, scan64, keep))
            if len(self.buffer) == self.delay:
                old, old_points, old_keep = self.buffer.popleft()
                if old != index:  # with delay 1 the scan's final labels are its online ones
                    revisions[old] = self._final(old_points, old_keep)
            self.belief.remove_far(location)
        else:
            scores[keep] = scores_of(logit_scan)
        t3 = time.perf_counter()
        self._steps += 1
        self.timing = {"map_ms": (t1 - t0) * 1e3, "network_ms": (t2 - t1) * 1e3, "belief_ms": (t3 - t2) * 1e3,
                       "scan_points_in": len(scan_in), "map_points_in": len(map_in), "map_points": len(self.local_map),
                       "belief_voxels": len(self.belief)}
        for part in PARTS:
            self._totals[part] += self.timing[part]
        return StepOutput(scores=scores, revisions=revisions)

    def _final(self, points: np.ndarray, keep: np.ndarray) -> np.ndarray:
        out = np.zeros(len(keep), np.float32)
        out[keep] = scores_of(self.belief.get(points))
        return out

    def flush(self) -> dict[int, np.ndarray]:
        """The scans still waiting for their delay take the belief at the end (MapMOS clears its buffer so)."""
        late = {index: self._final(points, keep) for index, points, keep in self.buffer}
        self.buffer.clear()
        return late
