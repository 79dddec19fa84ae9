"""``lmnet``: LMNet moving object segmentation (Chen et al., RA-L 2021) behind the step API.

Each scan becomes a range image (range, x, y, z, remission, normalised with the training
set's statistics) stacked with ``n_residuals`` residual images against the previous scans
moved into the current frame with the poses; a CNN labels pixels, and RangeNet++'s kNN
carries the labels back to every point.

Two networks (``variant`` in the parameters):

- ``salsanext``: the LiDAR-MOS release's SalsaNext (6.7 M parameters, 3 classes), read from a
  release model folder: ``lmnet:weights=model_salsanext_residual_8``. Projection, N,
  normalisation and kNN come from its ``arch_cfg.yaml``; inputs follow the release exactly
  (``convention=lmnet``) and points take the release's kNN votes (``vote=hard``).
- ``rangenet``: this project's small SalsaNext-style network (430 k parameters), trainable on a
  CPU in minutes with ``mos4d-bench train lmnet``; the shipped ``baselines/weights/lmnet_urban.pt``
  is one, trained on the ``v1`` inputs, with soft kNN votes.

A parameter the user leaves out takes the value the weights fix, else the default;
``param_sources()`` says which (``sequence``: the range-image geometry of the sequence's sensor).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from mos4d_bench.baselines.lmnet.release import LMNetWeights, from_bundle, read_weights
from mos4d_bench.baselines.range_image.network import RangeNet, parameter_count
from mos4d_bench.baselines.range_image.postprocess import knn_scores, rangenet_knn_votes, release_moving_scores
from mos4d_bench.baselines.range_image.projection import CONVENTIONS, RangeProjection
from mos4d_bench.baselines.range_image.residuals import Normalisation, ResidualHistory, base_channels, normalise
from mos4d_bench.method import Method, SequenceInfo, parse_value
from mos4d_bench.types import StepOutput
from mos4d_bench.weights import WeightsError, WeightsNotFoundError, resolve_settings, shipped_names, shipped_weights

WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"
# Table I's model (lmnet-urban-long in suites/common/models-synthetic-v2.toml): a plain `lmnet` is its row.
DEFAULT_WEIGHTS = WEIGHTS_DIR / "lmnet_urban_long" / "lmnet_urban_long.pt"
TRAIN_COMMAND = ("mos4d-bench train lmnet --data default --format synthetic --train 00,01,02,03 --val 08 "
                 "--out runs/lmnet --seed 0")
DEFAULTS: dict[str, Any] = {
    "H": None, "W": None, "fov_up": None, "fov_down": None, "n_residuals": 8, "min_range": 2.0, "max_range": 50.0,
    "convention": "lmnet", "knn": True, "k": 5, "search": 5, "sigma": 1.0, "cutoff": 1.0, "vote": "soft",
    "mean": None, "std": None,
}
GEOMETRY = ("H", "W", "fov_up", "fov_down")
TRAINED = ("n_residuals", "convention", *GEOMETRY)


def load_weights(path: str | Path) -> LMNetWeights:
    """Read a weights file, a LiDAR-MOS model folder or a shipped model by name, naming the shipped ones and
    the train command when it is missing."""
    found = shipped_weights(path, WEIGHTS_DIR)
    if not Path(found).exists():
        raise WeightsNotFoundError(
            f"lmnet weights {path} not found (shipped: {', '.join(shipped_names(WEIGHTS_DIR, 'lmnet*.pt'))}); "
            f"or train them with `{TRAIN_COMMAND}` and pass weights=runs/lmnet/best.pt (or a LiDAR-MOS model folder)")
    return read_weights(found)


def build_network(config: dict[str, Any]) -> RangeNet:
    return RangeNet(5 + int(config["n_residuals"]), tuple(config["widths"]), float(config.get("dropout", 0.0)))


def input_tensor(base: np.ndarray, mask: np.ndarray, residuals: np.ndarray, norm: Normalisation) -> np.ndarray:
    """(5 + N, H, W): normalised base channels, then the residuals unnormalised (as LMNet)."""
    return np.concatenate([normalise(base, mask, norm), residuals]).astype(np.float32)


def _bool(value: Any) -> bool:
    parsed = parse_value(value) if isinstance(value, str) else value
    if not isinstance(parsed, bool) and parsed not in (0, 1):
        raise ValueError(f"expected true or false, got {value!r}")
    return bool(parsed)


class LMNetMethod(Method):
    """Range-image residual CNN with kNN back-projection.

    Args:
        weights: a file from ``mos4d-bench train lmnet`` or a LiDAR-MOS release model folder
            (default: the shipped ``lmnet_urban.pt``).
        H, W, fov_up, fov_down: range-image geometry; a release folder fixes it, otherwise the
            sequence's sensor profile sets it (hdl64: 64 x 2048, +3 to -25 degrees).
        n_residuals: past scans compared with the current one; fixed by the weights.
        min_range, max_range: range limits of the residual images (LMNet: 2, 50 m).
        convention: ``lmnet`` (the release's projection and residuals) or ``v1``; fixed by the weights.
        knn: back-project with RangeNet++'s kNN (otherwise each point takes its pixel's value).
        k, search, sigma, cutoff: kNN parameters (5, 5, 1.0, 1.0 m).
        vote: ``hard`` (the release: neighbours vote with their pixel's label) or ``soft`` (the
            mean moving probability of the voters).
        strict: refuse values that contradict what the weights were trained with.
        device: torch device.
        threads: torch CPU threads, set at ``reset`` (default: leave torch's setting).
    """

    name = "lmnet"
    needs_poses = True
    trainer = "mos4d_bench.baselines.lmnet.train:train"

    def __init__(self, weights: str | LMNetWeights | None = None, H: int | None = None, W: int | None = None,
                 fov_up: float | None = None, fov_down: float | None = None, n_residuals: int | None = None,
                 knn: bool | None = None, k: int | None = None, search: int | None = None,
                 sigma: float | None = None, cutoff: float | None = None, vote: str | None = None,
                 convention: str | None = None, min_range: float | None = None, max_range: float | None = None,
                 strict: bool = True, device: str = "cpu", threads: int | None = None) -> None:
        if isinstance(weights, LMNetWeights):
            self.loaded, self.weights = weights, str(weights.path)
        else:
            self.weights = shipped_weights(weights, WEIGHTS_DIR) if weights else str(DEFAULT_WEIGHTS)
            self.loaded = load_weights(self.weights)
        self.strict = _bool(strict)
        user = {"H": H, "W": W, "fov_up": fov_up, "fov_down": fov_down, "n_residuals": n_residuals,
                "knn": knn, "k": k, "search": search, "sigma": sigma, "cutoff": cutoff, "vote": vote,
                "convention": convention, "min_range": min_range, "max_range": max_range}
        stored = self.loaded.settings
        if n_residuals is not None and int(n_residuals) != int(stored["n_residuals"]):
            raise WeightsError(f"n_residuals={n_residuals} but {self.weights} takes {stored['n_residuals']} "
                               f"residual images ({5 + int(stored['n_residuals'])} input channels)")
        values, sources = resolve_settings(DEFAULTS, user, stored, binding=TRAINED, strict=self.strict,
                                           file=self.weights)
        if values["convention"] not in CONVENTIONS or values["vote"] not in ("hard", "soft"):
            raise ValueError(f"lmnet: convention must be one of {CONVENTIONS} and vote hard or soft, "
                             f"got {values['convention']!r}, {values['vote']!r}")
        self.settings, self.sources = values, sources
        self.sources.update(weights="user" if weights else "default", variant="weights", weights_format="weights",
                            weights_sha256="weights", strict="user" if strict is not True else "default")
        for key in GEOMETRY:
            if values[key] is None:
                self.sources[key] = "sequence"
        self.geometry = {key: values[key] for key in GEOMETRY}
        self.n_residuals = int(values["n_residuals"])
        self.context = self.n_residuals  # residual images against the last n_residuals scans
        self.range_limits = (float(values["min_range"]), float(values["max_range"]))
        self.knn = {"k": int(values["k"]), "search": int(values["search"]), "sigma": float(values["sigma"]),
                    "cutoff": float(values["cutoff"])} if _bool(values["knn"]) else None
        self.norm = (Normalisation(np.asarray(values["mean"], np.float32), np.asarray(values["std"], np.float32))
                     if values["mean"] is not None else Normalisation.identity())
        self.device = device
        self.threads = threads
        self.model: torch.nn.Module | None = None
        self.history: ResidualHistory | None = None

    @classmethod
    def available(cls) -> bool:
        """Whether the shipped weights are present."""
        return DEFAULT_WEIGHTS.is_file()

    @classmethod
    def shipped(cls) -> list[str]:
        return shipped_names(WEIGHTS_DIR, "lmnet*.pt")

    @classmethod
    def from_bundle(cls, bundle: dict[str, Any], **params: Any) -> LMNetMethod:
        """A method around in-memory weights (the training command's validation, tests)."""
        return cls(weights=from_bundle(bundle, Path("<in memory>")), **params)

    def params(self) -> dict[str, Any]:
        geometry = dict(self.geometry)
        if self.history is not None:  # the geometry resolved from the sequence's sensor at reset
            proj = self.history.projection
            geometry = {"H": proj.H, "W": proj.W, "fov_up": proj.fov_up, "fov_down": proj.fov_down}
        s = self.settings
        return {"weights": self.weights, **geometry, "n_residuals": self.n_residuals,
                "min_range": self.range_limits[0], "max_range": self.range_limits[1], "convention": s["convention"],
                "knn": self.knn is not None, "k": int(s["k"]), "search": int(s["search"]), "sigma": float(s["sigma"]),
                "cutoff": float(s["cutoff"]), "vote": s["vote"],
                "mean": [float(v) for v in (s["mean"] if s["mean"] is not None else self.norm.mean)],
                "std": [float(v) for v in (s["std"] if s["std"] is not None else self.norm.std)],
                "strict": self.strict, "device": self.device, "threads": self.threads,
                "variant": self.loaded.variant, "weights_format": self.loaded.format,
                "weights_sha256": self.loaded.sha256}

    def param_sources(self) -> dict[str, str]:
        """Where each setting came from: ``user``, ``weights``, ``sequence`` or ``default``."""
        return dict(self.sources)

    @property
    def parameter_count(self) -> int:
        return parameter_count(self._load())

    def _load(self) -> torch.nn.Module:
        if self.model is None:
            self.model = self.loaded.model()
            # channels-last convolutions run ~25 % faster on CPU (oneDNN) and no slower on GPU.
            self.model.to(self.device, memory_format=torch.channels_last).eval()
        return self.model

    def reset(self, info: SequenceInfo) -> None:
        if self.threads:
            torch.set_num_threads(int(self.threads))
        self._load()
        meta = info.provenance.get("meta") or {}
        projection = RangeProjection.for_sensor(info.sensor or meta.get("sensor"), meta,
                                                convention=self.settings["convention"], **self.geometry)
        self.history = ResidualHistory(projection, self.n_residuals, *self.range_limits)

    def _pixel_outputs(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(H, W) moving score and (H, W) class label (static 1 / moving 2 for the one-logit network)."""
        model = self._load()
        h, w = x.shape[-2:]
        with torch.inference_mode():
            batch = torch.from_numpy(x)[None].to(self.device)
            if self.loaded.output == "class_probs":  # SalsaNext halves H and W four times
                batch = F.pad(batch, (0, (-w) % 16, 0, (-h) % 16))
            out = model(batch.contiguous(memory_format=torch.channels_last))[0, :, :h, :w].float().cpu()
        if self.loaded.output == "moving_logit":
            prob = torch.sigmoid(out[0]).numpy()
            return prob, np.where(prob > 0.5, 2, 1)
        moving = self.loaded.moving
        others = [c for c in range(out.shape[0]) if c not in moving]
        p_moving = out[moving].sum(0)
        # > 0.5 exactly when a moving class has the largest probability: the release's argmax.
        score = p_moving / (p_moving + out[others].max(0).values).clamp(min=1e-12)
        return score.numpy(), out.argmax(0).numpy()

    def step(self, observation: dict[str, Any]) -> StepOutput:
        if self.history is None:
            raise RuntimeError("lmnet: reset(sequence_info) must be called before step")
        points = np.asarray(observation["points"], dtype=np.float32)
        proj, residuals = self.history.push(points, np.asarray(observation["pose"], np.float64))
        score, labels = self._pixel_outputs(input_tensor(base_channels(proj), proj.mask, residuals, self.norm))
        if self.knn is None:
            scores = score[proj.py, proj.px]
        elif self.settings["vote"] == "soft":
            scores = knn_scores(proj.range, score, proj.py, proj.px, proj.depth, **self.knn)
        else:
            moving = self.loaded.moving or [2]
            nclasses = max(self.loaded.nclasses, 3)
            votes = rangenet_knn_votes(proj.range, labels, proj.py, proj.px, proj.depth, nclasses, **self.knn)
            scores = release_moving_scores(votes, moving)
        return StepOutput(scores=np.asarray(scores, dtype=np.float32))
