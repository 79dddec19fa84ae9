"""SemanticKITTI layout: ``ROOT/sequences/XX/{velodyne,labels,calib.txt,poses.txt,times.txt}``.

Scans and labels are paired by frame number, never by sorted position: the official
evaluation script pairs by sorted order, so one missing file shifts every later pair.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from mos4d_bench.datasets.base import SEMANTICKITTI_POLICY, LabelPolicy, Sequence, resolve_frames
from mos4d_bench.datasets.kitti_io import (
    DatasetError,
    camera_to_lidar_poses,
    frame_numbers,
    read_bin,
    read_calib,
    read_label,
    read_poses,
    read_times,
)
from mos4d_bench.types import Scan

DEFAULT_SCAN_PERIOD = 0.1


def sequence_name(root: str | Path, sequence: str | int) -> str:
    """The folder under ``ROOT/sequences`` that a sequence id names: as written (``0002``, ``1072``,
    ``drive_a``), else zero-padded to two digits (``8`` -> ``08``); both existing is ambiguous (one line).

    Raises:
        DatasetError: neither exists, or both do.
    """
    sequences = Path(root) / "sequences"
    written = str(sequence)
    candidates = list(dict.fromkeys([written, f"{int(written):02d}" if written.isdigit() else written]))
    found = [name for name in candidates if (sequences / name).is_dir()]
    if len(found) > 1:
        raise DatasetError(f"{sequences}: sequence {written!r} is ambiguous: both {' and '.join(found)} exist; "
                           "name the folder exactly")
    if not found:
        known = sorted(p.name for p in sequences.glob("*") if p.is_dir()) if sequences.is_dir() else []
        nor = f"nor {candidates[-1]}; " if len(candidates) > 1 else ""
        raise DatasetError(f"{sequences / written}: no such sequence folder "
                           f"({nor}found: {', '.join(known) or 'no sequences/ folder'})")
    return found[0]


def sequence_dir(root: str | Path, sequence: str | int) -> Path:
    """``ROOT/sequences/XX`` (:func:`sequence_name`: ``0002`` as written, ``8`` as ``08``)."""
    return Path(root) / "sequences" / sequence_name(root, sequence)


class SemanticKittiSequence(Sequence):
    """A SemanticKITTI (or LiDAR-MOS layout) sequence read lazily from disk."""

    format = "semantickitti"
    policy: LabelPolicy = SEMANTICKITTI_POLICY
    calib_required = True

    def __init__(self, root: str | Path, sequence: str | int, frames: Any = None, *,
                 poses_required: bool = True) -> None:
        folder = sequence_dir(root, sequence)
        self.folder = folder
        scans = frame_numbers(folder / "velodyne", ".bin")
        if not scans:
            raise DatasetError(f"{folder / 'velodyne'}: no NNNNNN.bin scans found")
        chosen = resolve_frames(list(scans), frames, folder)
        self._scan_files = [scans[f] for f in chosen]

        labels_dir = folder / "labels"
        self._label_files: list[Path] | None = None
        if labels_dir.is_dir():
            labels = frame_numbers(labels_dir, ".label")
            missing = [f for f in chosen if f not in labels]
            if missing:
                raise DatasetError(
                    f"{labels_dir}: no label for frame {missing[0]:06d}"
                    + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else "")
                    + "; scans and labels are paired by frame number"
                )
            self._label_files = [labels[f] for f in chosen]
        extras = frame_numbers(folder / "extras", ".npz")
        self._extras_files = [extras.get(f) for f in chosen] if extras else None

        provenance: dict[str, Any] = {"root": str(Path(root).resolve())}
        poses, provenance["pose_source"] = self._read_poses(folder, chosen, poses_required)
        timestamps, provenance["time_source"] = self._read_times(folder, chosen)
        # Writers that know more (the simulator: domain, sensor, seed) leave it in meta.json.
        meta = folder / "meta.json"
        if meta.is_file():
            try:
                provenance["meta"] = json.loads(meta.read_text())
            except json.JSONDecodeError as exc:
                raise DatasetError(f"{meta}: not valid JSON ({exc})") from None
        super().__init__(folder.name, chosen, poses, timestamps, self.policy, provenance)

    # ------------------------------------------------------------ metadata

    def _read_poses(self, folder: Path, chosen: list[int], required: bool = True) -> tuple[np.ndarray | None,
                                                                                            dict[str, Any]]:
        """The LiDAR poses of ``poses.txt`` (camera frame, moved by ``calib.txt``'s Tr). Not ``required`` (another
        pose source replaces them), missing files give none: the sequence's own poses are then only the
        reference its replacement's errors are measured against, when present."""
        calib_path, poses_path = folder / "calib.txt", folder / "poses.txt"
        note = folder / "poses_source.txt"  # tools that write odometry (--pose-noise, SuMa) leave a note
        kind = note.read_text().strip() if note.is_file() else None
        if kind == "identity":  # `convert --poses identity`: the file holds no motion
            return None, {"source": "identity", "file": str(poses_path),
                          "note": "poses.txt holds identity poses (poses_source.txt: identity)"}
        usable = poses_path.is_file() and (calib_path.is_file() or not self.calib_required)
        if not usable:
            absent = poses_path if not poses_path.is_file() else calib_path
            if required:
                raise DatasetError(f"{absent}: {'poses' if absent == poses_path else 'calibration'} file is missing "
                                   "(the format's own poses need it); give --poses kiss-icp, identity or a poses file "
                                   "to run without it")
            return None, {"source": "file", "note": f"no {absent.name}: the sequence's own poses are not available"}
        if calib_path.is_file() or self.calib_required:
            tr = read_calib(calib_path)["Tr"]
            calib_note = str(calib_path)
        else:
            tr = np.eye(4)
            calib_note = "missing calib.txt: identity Tr assumed"
        cam = read_poses(poses_path, chosen[-1] + 1)
        source = {"file": str(poses_path), "frame": "camera (inv(Tr) @ P @ Tr)", "calib": calib_note}
        if kind:
            source["kind"] = kind
        return camera_to_lidar_poses(cam[chosen], tr), source

    def _read_times(self, folder: Path, chosen: list[int]) -> tuple[np.ndarray, str]:
        times_path = folder / "times.txt"
        if times_path.is_file():
            return read_times(times_path, chosen[-1] + 1)[chosen], str(times_path)
        return np.asarray(chosen, dtype=np.float64) * DEFAULT_SCAN_PERIOD, "missing times.txt: 10 Hz assumed"

    @property
    def has_labels(self) -> bool:
        return self._label_files is not None

    # ------------------------------------------------------------ scans

    def source_files(self) -> list[Path]:
        return list(self._scan_files)

    def _load(self, i: int, pose: np.ndarray, timestamp: float) -> Scan:
        path = self._scan_files[i]
        raw = read_bin(path)
        scan = Scan(
            index=self.frames[i],
            timestamp=timestamp,
            points=raw[:, :3],
            remission=raw[:, 3],
            pose=pose,
        )
        if self._label_files is not None:
            scan.semantic, scan.instance = read_label(self._label_files[i], len(raw))
            scan.labels = self.label_policy(scan.semantic)
        if self._extras_files is not None and self._extras_files[i] is not None:
            scan.extras.update(_read_extras(self._extras_files[i], len(raw)))
        return self._drop_nonfinite(scan, path, raw)


def _read_extras(path: Path, n_points: int) -> dict[str, np.ndarray]:
    with np.load(path) as data:
        out = {k: data[k] for k in data.files}
    for key, value in out.items():
        if value.ndim and len(value) != n_points:
            raise DatasetError(f"{path}: extra '{key}' has {len(value)} entries but its scan has {n_points} points")
    return out
