"""Training data for lmnet: per-scan input images cached on disk, statistics, augmented crops.

Like LMNet, residual images are computed once per scan and stored (here as float16
memory maps next to the run); training then reads random azimuth crops of them, which
keeps an epoch cheap on a CPU while inference still sees the full 360-degree image.
"""

from __future__ import annotations

import hashlib
import json
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mos4d_bench.baselines.range_image.projection import RangeProjection
from mos4d_bench.baselines.range_image.residuals import Normalisation, ResidualHistory, base_channels
from mos4d_bench.progress import track


@dataclass
class CachedSequence:
    """Cached inputs of one sequence: ``inputs`` (n, 5 + N, H, W) float16 with raw base channels
    and residuals, ``labels`` (n, H, W) int8 (-1 for empty or ignored pixels)."""

    name: str
    inputs: np.ndarray
    labels: np.ndarray
    frames: list[int]

    def __len__(self) -> int:
        return len(self.frames)


def cache_key(*parts: object) -> str:
    return hashlib.sha1(json.dumps([str(p) for p in parts]).encode()).hexdigest()[:10]


def reopen_cache(name: str, folder: Path) -> CachedSequence | None:
    """A complete cache in ``folder`` (its ``done.json`` is written last), memory-mapped; else None.

    Creates ``folder`` so that a cache can be written there next.
    """
    folder.mkdir(parents=True, exist_ok=True)
    done = folder / "done.json"
    if not done.is_file():
        return None
    return CachedSequence(name, np.load(folder / "inputs.npy", mmap_mode="r"),
                          np.load(folder / "labels.npy", mmap_mode="r"), json.loads(done.read_text())["frames"])


def cache_sequence(seq, projection: RangeProjection, n_residuals: int, folder: Path, stride: int = 1,
                   min_range: float = 2.0, max_range: float = 50.0) -> CachedSequence:
    """Compute (or reopen) the cached inputs of every ``stride``-th scan of ``seq``.

    Past scans for the residuals are the sequence's true predecessors, whatever the stride.
    A cache is complete only once ``done.json`` exists; an interrupted one is rebuilt.
    """
    cached = reopen_cache(seq.name, folder)
    if cached is not None:
        return cached
    if not seq.has_labels:
        raise ValueError(f"sequence {seq.name} has no labels; lmnet training needs them")
    chosen = list(range(0, len(seq), stride))
    shape = (len(chosen), 5 + n_residuals, projection.H, projection.W)
    inputs = np.lib.format.open_memmap(folder / "inputs.npy", mode="w+", dtype=np.float16, shape=shape)
    labels = np.lib.format.open_memmap(folder / "labels.npy", mode="w+", dtype=np.int8,
                                       shape=(len(chosen), projection.H, projection.W))
    history = ResidualHistory(projection, n_residuals, min_range, max_range)
    wanted, row = set(chosen), 0
    # Only the last n_residuals scans matter; keep them so that strided scans still get true residuals.
    recent: deque = deque(maxlen=n_residuals)
    for i in track(range(len(seq)), description=f"caching lmnet inputs of sequence {seq.name}"):
        if i not in wanted:
            scan = seq[i]
            recent.append((scan.points.astype(np.float32), scan.pose))
            continue
        scan = seq[i]
        history.past.clear()
        history.past.extend(recent)
        proj, residuals = history.push(scan.points4(), scan.pose)
        inputs[row, :5] = base_channels(proj)
        inputs[row, 5:] = residuals
        pixel_labels = np.full(proj.index.shape, -1, dtype=np.int8)
        pixel_labels[proj.mask] = scan.labels[proj.index[proj.mask]]  # as the release: labels * mask
        labels[row] = pixel_labels
        recent.append((scan.points.astype(np.float32), scan.pose))
        row += 1
    inputs.flush()
    labels.flush()
    frames = [seq.frames[i] for i in chosen]
    (folder / "done.json").write_text(json.dumps({"sequence": seq.name, "frames": frames}))
    return CachedSequence(seq.name, inputs, labels, frames)


def normalisation(caches: list[CachedSequence], max_scans: int = 64) -> Normalisation:
    """Mean and std of range, x, y, z, remission over valid pixels of evenly spaced training scans."""
    total = sum(len(c) for c in caches)
    pick = set(np.linspace(0, total - 1, min(max_scans, total)).round().astype(int).tolist())
    sums, sqs, count, k = np.zeros(5), np.zeros(5), 0, 0
    for cache in caches:
        for i in range(len(cache)):
            if k in pick:
                base = np.asarray(cache.inputs[i, :5], dtype=np.float64)
                valid = base[0] > 0
                sums += base[:, valid].sum(1)
                sqs += (base[:, valid] ** 2).sum(1)
                count += int(valid.sum())
            k += 1
    mean = sums / max(count, 1)
    std = np.sqrt(np.maximum(sqs / max(count, 1) - mean**2, 1e-12))
    return Normalisation(mean.astype(np.float32), np.maximum(std, 1e-3).astype(np.float32))


def load_batch(caches: list[CachedSequence], items: list[tuple[int, int]], norm: Normalisation,
               crop: int | None = None, rng: np.random.Generator | None = None, flip: bool = True
               ) -> tuple[torch.Tensor, torch.Tensor]:
    """A batch of normalised inputs and labels; with ``rng``, augmented.

    Augmentation: a random azimuth crop of ``crop`` columns (a yaw rotation of the scan, seen
    through a window) and a random left-right mirror, which mirrors the scene in y, so the
    y channel changes sign; residuals are mirror-invariant.
    """
    xs, ys = [], []
    for c, i in items:
        x = np.asarray(caches[c].inputs[i], dtype=np.float32)
        y = np.asarray(caches[c].labels[i], dtype=np.int64)
        if rng is not None:
            W = x.shape[-1]
            if crop and crop < W:
                # Roll before cropping so that crops may wrap around the rear seam like the scan does.
                shift = int(rng.integers(W))
                x, y = np.roll(x, shift, axis=-1)[..., :crop], np.roll(y, shift, axis=-1)[..., :crop]
            if flip and rng.random() < 0.5:
                x, y = x[..., ::-1].copy(), y[..., ::-1].copy()
                x[2] = -x[2]
        valid = x[0] > 0
        x[:5] = (x[:5] - norm.mean[:, None, None]) / norm.std[:, None, None]
        x[:5, ~valid] = 0.0
        xs.append(x)
        ys.append(y)
    return torch.from_numpy(np.stack(xs)), torch.from_numpy(np.stack(ys))
