"""The :class:`Sequence` every reader returns, and the label policy that maps raw ids to MOS labels."""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from copy import deepcopy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mos4d_bench.types import IGNORE, MOVING, STATIC, Scan


@dataclass(frozen=True)
class LabelPolicy:
    """Maps raw semantic ids (lower 16 bits of a ``.label``) to -1 ignore / 0 static / 1 moving.

    Attributes:
        name: shown in provenance.
        ignore_ids: raw ids that never count.
        moving_above: ids strictly greater than this are moving (LiDAR-MOS: 250).
    """

    name: str
    ignore_ids: tuple[int, ...]
    moving_above: int = 250
    _table: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # A 64k lookup table turns the mapping into one gather per scan.
        table = np.full(1 << 16, STATIC, dtype=np.int8)
        table[self.moving_above + 1 :] = MOVING
        table[list(self.ignore_ids)] = IGNORE
        object.__setattr__(self, "_table", table)

    def __call__(self, semantic: np.ndarray) -> np.ndarray:
        # np.take is about twice as fast as fancy indexing on the strided uint16 view a reader returns.
        return np.take(self._table, semantic)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "ignore_ids": list(self.ignore_ids), "moving_above": self.moving_above}


SEMANTICKITTI_POLICY = LabelPolicy("semantickitti-mos", ignore_ids=(0, 1))
APOLLO_POLICY = LabelPolicy("apollo-mos", ignore_ids=())


def resolve_frames(available: list[int], frames: Any, where: Path) -> list[int]:
    """Select frame numbers by a slice or a (start, stop) pair of frame numbers (stop exclusive)."""
    if frames is None:
        return available
    if isinstance(frames, slice):
        if frames.step not in (None, 1):
            return [f for f in available if f in set(range(frames.start or 0, frames.stop or 1 << 62, frames.step))]
        start, stop = frames.start, frames.stop
    else:
        try:
            start, stop = frames
        except (TypeError, ValueError):
            raise ValueError(f"frames must be a slice or a (start, stop) pair, got {frames!r}") from None
    lo = -1 if start is None else int(start)
    hi = 1 << 62 if stop is None else int(stop)
    chosen = [f for f in available if lo <= f < hi]
    span = f"{available[0]}..{available[-1]}" if available else "none"
    if not chosen:
        raise ValueError(f"{where}: no scans in frames [{start}, {stop}) (available: {span})")
    if (stop is not None and hi > available[-1] + 1) or (start is not None and lo < available[0]):
        warnings.warn(f"{where}: frames [{start}, {stop}) reach past the available frames {span}; "
                      f"using the {len(chosen)} scans in between", FramesClippedWarning, stacklevel=2)
    return chosen


class FramesClippedWarning(UserWarning):
    """A frame range reached past the scans there are (the run uses the ones in between)."""


class Sequence:
    """A named, sized, indexable, lazy reader of :class:`Scan` s.

    Subclasses implement :meth:`_load` for one frame; poses and timestamps are small
    and read eagerly, scans are read on access and never cached.

    Attributes:
        name: the sequence id (e.g. ``"08"``).
        frames: the frame numbers of the scans, in order.
        poses: (len, 4, 4) LiDAR-to-world poses, or None when the sequence has none.
        timestamps: (len,) seconds.
        label_policy: how raw ids map to MOS labels.
        provenance: format, root, sequence, frame range, label policy and pose source.
    """

    format: str = "base"
    # Pose sources this reader offers beyond file / kiss-icp / identity / a path (see datasets.poses).
    named_pose_sources: tuple[str, ...] = ()

    def __init__(
        self,
        name: str,
        frames: list[int],
        poses: np.ndarray | None,
        timestamps: np.ndarray,
        label_policy: LabelPolicy | None,
        provenance: dict[str, Any],
    ) -> None:
        self.name = name
        self.frames = frames
        self.poses = poses
        self.timestamps = timestamps
        self.label_policy = label_policy
        self.provenance = {
            "format": self.format,
            "sequence": name,
            "frames": [frames[0], frames[-1] + 1] if frames else [0, 0],
            "n_scans": len(frames),
            "label_policy": label_policy.describe() if label_policy else None,
            **provenance,
        }
        self._warned_nonfinite = False

    @property
    def has_poses(self) -> bool:
        return self.poses is not None

    @property
    def has_labels(self) -> bool:
        return False

    @property
    def has_point_times(self) -> bool:
        """True when scans carry per-point timestamps (``scan.extras["time"]``, s), e.g. for deskewing."""
        return False

    def source_files(self) -> list[Path]:
        """The files the chosen frames are read from (their identity keys caches such as KISS-ICP's poses)."""
        raise NotImplementedError(f"{type(self).__name__} does not list its source files")

    def source_identity(self) -> list[Any]:
        """Path, size and modification time of every source file, plus :meth:`source_facts`."""
        out: list[Any] = []
        for path in self.source_files():
            st = Path(path).stat()
            out.append([str(Path(path).resolve()), st.st_size, st.st_mtime_ns])
        return out + [self.source_facts()]

    def source_facts(self) -> dict[str, Any]:
        """Reader options that change what the files yield (e.g. a bag's topic)."""
        return {"format": self.format}

    def named_poses(self, name: str) -> tuple[np.ndarray, dict[str, Any]]:
        """The poses of a source in :attr:`named_pose_sources`, and their provenance record."""
        raise ValueError(f"{self.format} offers no pose source {name!r}")

    @property
    def scan_period(self) -> float:
        """Median time between scans (s); 0.1 for a single scan."""
        return float(np.median(np.diff(self.timestamps))) if len(self.timestamps) > 1 else 0.1

    def __len__(self) -> int:
        return len(self.frames)

    def slice(self, start: int, stop: int) -> SequenceSlice:
        """The scans at positions ``start:stop`` as a sequence of their own (see :class:`SequenceSlice`)."""
        return SequenceSlice(self, start, stop)

    def __iter__(self) -> Iterator[Scan]:
        for i in range(len(self)):
            yield self[i]

    def __getitem__(self, i: int) -> Scan:
        if not isinstance(i, (int, np.integer)):
            raise TypeError(f"sequence indices are integers, got {type(i).__name__}")
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"scan {i} out of range for sequence {self.name} with {n} scans")
        i = int(i) % n
        pose = self.poses[i] if self.poses is not None else np.eye(4)
        return self._load(i, pose, float(self.timestamps[i]))

    def _load(self, i: int, pose: np.ndarray, timestamp: float) -> Scan:
        raise NotImplementedError

    def _drop_nonfinite(self, scan: Scan, path: Path, raw: np.ndarray | None = None) -> Scan:
        """Drop points with NaN/inf coordinates, keeping labels and extras aligned.

        The kept points' positions in the file go to ``scan.source_index`` so that the
        prediction export can still write one value per input point.

        Args:
            scan: the scan as read.
            path: named in the warning.
            raw: the contiguous buffer ``points`` and ``remission`` are views of (a ``.bin``'s
                (M, 4)), if any: one contiguous check instead of two strided ones.
        """
        if raw is not None:
            finite_all = bool(np.isfinite(raw).all())
        else:
            finite_all = bool(np.isfinite(scan.points).all())
            finite_all = finite_all and (scan.remission is None or bool(np.isfinite(scan.remission).all()))
        if finite_all:
            return scan
        finite = np.isfinite(scan.points).all(axis=1)
        if scan.remission is not None:
            finite &= np.isfinite(scan.remission)
        n_bad = int((~finite).sum())
        if not self._warned_nonfinite:
            warnings.warn(f"{path}: dropped {n_bad} points with non-finite coordinates "
                          "(further files of this sequence are not reported)", stacklevel=3)
            self._warned_nonfinite = True
        keep = np.flatnonzero(finite)
        for name in ("points", "remission", "labels", "semantic", "instance"):
            value = getattr(scan, name)
            if value is not None:
                setattr(scan, name, value[keep])
        for key, value in list(scan.extras.items()):
            if isinstance(value, np.ndarray) and len(value) == scan.n_source:
                scan.extras[key] = value[keep]
        scan.extras["n_dropped_nonfinite"] = n_bad
        scan.source_index = keep
        return scan


class SequenceSlice(Sequence):
    """Scans ``start:stop`` (positions) of an open sequence, each exactly as the whole sequence gives it.

    Poses, timestamps and labels are the parent's: a pose source estimated over the whole sequence
    (KISS-ICP's odometry starts at its first scan) stays what it was, which opening the same frames
    afresh would not give. A method replaying the slice sees the scans the whole replay shows there;
    the revalidation probe (:mod:`mos4d_bench.suites.revalidate`) is built on that. Its provenance
    names the slice's frames (what a memo of a method's outputs is keyed by) and the parent's.
    """

    def __init__(self, parent: Sequence, start: int, stop: int) -> None:
        if not 0 <= start < stop <= len(parent):
            raise ValueError(f"slice [{start}, {stop}) is not inside sequence {parent.name} of {len(parent)} scans")
        self.parent, self.offset = parent, start
        self.format = parent.format
        self.named_pose_sources = parent.named_pose_sources
        kept = {k: deepcopy(v) for k, v in parent.provenance.items() if k not in ("frames", "n_scans")}
        super().__init__(parent.name, parent.frames[start:stop],
                         None if parent.poses is None else parent.poses[start:stop],
                         parent.timestamps[start:stop], parent.label_policy,
                         {**kept, "slice_of": parent.provenance.get("frames")})

    @property
    def has_labels(self) -> bool:
        return self.parent.has_labels

    @property
    def has_point_times(self) -> bool:
        return self.parent.has_point_times

    @property
    def scan_period(self) -> float:
        return self.parent.scan_period  # a short slice's median gap is not the sequence's

    def source_files(self) -> list[Path]:
        return self.parent.source_files()

    def source_facts(self) -> dict[str, Any]:
        return self.parent.source_facts()

    def _load(self, i: int, pose: np.ndarray, timestamp: float) -> Scan:
        return self.parent._load(self.offset + i, pose, timestamp)
