"""HeLiMOS (Lim et al., IROS 2024): moving-object labels for four heterogeneous LiDARs on one drive.

Layout (the release's ``Deskewed_LiDAR`` folder is the root)::

    ROOT/{train,val,test}.txt                  frame numbers of the labelled frames of each split
    ROOT/<Sensor>/velodyne/NNNNNN.bin          Sensor: Velodyne, Ouster, Aeva, Avia
    ROOT/<Sensor>/labels/NNNNNN.label
    ROOT/<Sensor>/calib.txt                    Tr (a ``calib_time:`` line is skipped)
    ROOT/<Sensor>/poses.txt, times.txt         optional (else: --poses kiss-icp, 10 Hz)

``sequence`` is the sensor name, optionally with a split as 4DMOS names it: ``"Velodyne/test"``
(or ``"Velodyne/test.txt"``; a split file inside the sensor folder wins over the root's). The
split marks the labelled frames: every scan is stepped (multi-scan methods need the ones before),
but scans outside the split, or without a label file, score as ignored. Labels follow the
SemanticKITTI policy (0 and 1 ignored, > 250 moving).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mos4d_bench.datasets.base import SEMANTICKITTI_POLICY, Sequence, resolve_frames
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
from mos4d_bench.types import IGNORE, Scan

SENSORS = ("Velodyne", "Ouster", "Aeva", "Avia")
SPLITS = ("train", "val", "test")
DEFAULT_SCAN_PERIOD = 0.1


def read_split(path: Path) -> set[int]:
    """A split file: whitespace-separated frame numbers."""
    try:
        return {int(v) for v in path.read_text().split()}
    except ValueError as exc:
        raise DatasetError(f"{path}: not a list of frame numbers ({exc})") from None


class HelimosSequence(Sequence):
    """One sensor of the HeLiMOS release, optionally with a split marking the labelled frames.

    Args:
        root: the folder holding the sensor folders and split files.
        sequence: ``"Velodyne"``, ``"Ouster"``, ``"Aeva"``, ``"Avia"``, or ``"SENSOR/SPLIT"``.
        frames: a frame range, as for every reader.
        split: ``"train"``, ``"val"`` or ``"test"`` (the same as ``"SENSOR/SPLIT"``).
    """

    format = "helimos"
    policy = SEMANTICKITTI_POLICY

    def __init__(self, root: str | Path, sequence: str, frames: Any = None, split: str | None = None, *,
                 poses_required: bool = True) -> None:
        root = Path(root)
        sensor, _, named_split = str(sequence).partition("/")
        split = split or (named_split.removesuffix(".txt") if named_split else None)
        folder = root / sensor
        if not (folder / "velodyne").is_dir():
            found = sorted(p.name for p in root.iterdir() if (p / "velodyne").is_dir()) if root.is_dir() else []
            raise DatasetError(f"{folder}: no such HeLiMOS sensor folder (sensors there: {', '.join(found) or 'none'}; "
                               f"the release has {', '.join(SENSORS)})")
        self.folder, self.sensor, self.split = folder, sensor, split
        scans = frame_numbers(folder / "velodyne", ".bin")
        if not scans:
            raise DatasetError(f"{folder / 'velodyne'}: no NNNNNN.bin scans found")
        chosen = resolve_frames(list(scans), frames, folder)
        self._scan_files = [scans[f] for f in chosen]
        labels = frame_numbers(folder / "labels", ".label")
        provenance: dict[str, Any] = {"root": str(root.resolve()), "sensor": sensor, "split": split}
        if split is not None:
            split_path = next((p for p in (folder / f"{split}.txt", root / f"{split}.txt") if p.is_file()), None)
            if split_path is None:
                have = sorted({p.stem for d in (root, folder) for p in d.glob("*.txt") if p.stem in SPLITS})
                raise DatasetError(f"{root / f'{split}.txt'}: no such split file "
                                   f"(splits there: {', '.join(have) or 'none'})")
            marked = read_split(split_path)
            labels = {f: p for f, p in labels.items() if f in marked}
            provenance["split_file"] = str(split_path)
        self._label_files = [labels.get(f) for f in chosen] if (folder / "labels").is_dir() else None
        provenance["labelled_scans"] = sum(p is not None for p in self._label_files or [])

        poses = None
        # calib.txt's Tr moves the camera-frame poses.txt: without it (and another pose source) there is no reference.
        usable = (folder / "poses.txt").is_file() and (poses_required or (folder / "calib.txt").is_file())
        if usable:
            tr = read_calib(folder / "calib.txt")["Tr"]
            poses = camera_to_lidar_poses(read_poses(folder / "poses.txt", chosen[-1] + 1)[chosen], tr)
            provenance["pose_source"] = {"source": "file", "file": str(folder / "poses.txt"),
                                         "frame": "camera (inv(Tr) @ P @ Tr)", "calib": str(folder / "calib.txt")}
        else:
            provenance["pose_source"] = None
        if (folder / "times.txt").is_file():
            timestamps = read_times(folder / "times.txt", chosen[-1] + 1)[chosen]
            provenance["time_source"] = str(folder / "times.txt")
        else:
            timestamps = np.asarray(chosen, dtype=np.float64) * DEFAULT_SCAN_PERIOD
            provenance["time_source"] = "missing times.txt: 10 Hz assumed"
        super().__init__(sensor if split is None else f"{sensor}/{split}", chosen, poses, timestamps, self.policy,
                         provenance)

    @property
    def has_labels(self) -> bool:
        return self._label_files is not None

    def source_files(self) -> list[Path]:
        return list(self._scan_files)

    def _load(self, i: int, pose: np.ndarray, timestamp: float) -> Scan:
        path = self._scan_files[i]
        raw = read_bin(path)
        scan = Scan(index=self.frames[i], timestamp=timestamp, points=raw[:, :3], remission=raw[:, 3], pose=pose)
        if self._label_files is not None:
            label_file = self._label_files[i]
            if label_file is None:  # outside the split, or not labelled: stepped, scored as ignored
                scan.labels = np.full(len(raw), IGNORE, np.int8)
            else:
                scan.semantic, scan.instance = read_label(label_file, len(raw))
                scan.labels = self.label_policy(scan.semantic)
        return self._drop_nonfinite(scan, path)
