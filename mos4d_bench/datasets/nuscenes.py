"""nuScenes through the ``nuscenes-devkit`` (``v1.0-mini``, ``v1.0-trainval``, ``v1.0-test``).

``sequence`` is a scene name (``scene-0061``); its ``LIDAR_TOP`` sweeps in order, from the
scene's first keyframe, with the LiDAR->world pose ``ego_pose @ calibrated_sensor`` (as
:attr:`Scan.pose`) and the sweep's timestamp (seconds since the first). The points are the
devkit's ``LidarPointCloud`` (x, y, z, intensity); intensity 0..255 becomes remission 0..1.

MOS labels (keyframes only, from the annotation boxes): a point inside a box whose attribute is
``vehicle.moving``, ``cycle.with_rider`` or ``pedestrian.moving`` is moving, every other point of
a keyframe static; sweeps between keyframes are unlabelled (every point ignored, still stepped).
As raw ids (``scan.semantic``, and what ``convert`` writes): 251 moving, 9 static, 0 ignored.

Install: ``pip install --no-deps nuscenes-devkit==1.2.0`` and ``pip install 'mos4d-bench[nuscenes]'``
(its run-time imports): the devkit pins numpy < 2 but runs on numpy 2, which the rest needs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mos4d_bench.datasets.base import LabelPolicy, Sequence, resolve_frames
from mos4d_bench.datasets.kitti_io import DatasetError
from mos4d_bench.types import EXPORT_MOVING, EXPORT_STATIC, IGNORE, Scan

MOVING_ATTRIBUTES = ("vehicle.moving", "cycle.with_rider", "pedestrian.moving")
CHANNEL = "LIDAR_TOP"
INTENSITY_MAX = 255.0  # LIDAR_TOP's intensity range
NUSCENES_POLICY = LabelPolicy("nuscenes-mos (boxes: vehicle.moving, cycle.with_rider, pedestrian.moving)",
                              ignore_ids=(0,))
_DATABASES: dict[tuple[str, str], Any] = {}  # (root, version) -> NuScenes: the tables load once per process


def database(root: Path, version: str) -> Any:
    """The devkit's ``NuScenes`` for ``root`` and ``version`` (loaded once per process)."""
    try:
        from nuscenes.nuscenes import NuScenes
    except ImportError:
        raise ImportError("reading nuScenes needs nuscenes-devkit: pip install --no-deps nuscenes-devkit==1.2.0 "
                          "'mos4d-bench[nuscenes]'") from None
    if not (root / version).is_dir():
        found = [p.name for p in root.iterdir() if p.is_dir() and p.name.startswith("v1.")] if root.is_dir() else []
        raise DatasetError(f"{root / version}: no such nuScenes version "
                           f"(versions there: {', '.join(sorted(found)) or 'none'})")
    key = (str(root.resolve()), version)
    if key not in _DATABASES:
        _DATABASES[key] = NuScenes(version=version, dataroot=str(root), verbose=False)
    return _DATABASES[key]


def transform(translation: list[float], rotation: list[float]) -> np.ndarray:
    from nuscenes.utils.geometry_utils import transform_matrix
    from pyquaternion import Quaternion

    return transform_matrix(translation, Quaternion(rotation))


class NuscenesSequence(Sequence):
    """The ``LIDAR_TOP`` sweeps of one nuScenes scene.

    Args:
        root: the dataroot (holding ``samples/``, ``sweeps/`` and the version folders).
        sequence: the scene name, e.g. ``"scene-0061"``.
        frames: a frame range (sweep numbers within the scene), as for every reader.
        version: the table version folder, e.g. ``"v1.0-mini"``.
    """

    format = "nuscenes"
    policy = NUSCENES_POLICY

    def __init__(self, root: str | Path, sequence: str, frames: Any = None, version: str = "v1.0-mini") -> None:
        root = Path(root)
        nusc = database(root, version)
        self.nusc, self.root, self.version = nusc, root, version
        scenes = {s["name"]: s for s in nusc.scene}
        if str(sequence) not in scenes:
            raise DatasetError(f"{root / version}: no scene {sequence!r} "
                               f"(scenes: {', '.join(sorted(scenes)) or 'none'})")
        scene = scenes[str(sequence)]
        first = nusc.get("sample", scene["first_sample_token"])
        token, tokens = first["data"][CHANNEL], []
        while token:
            record = nusc.get("sample_data", token)
            if nusc.get("sample", record["sample_token"])["scene_token"] != scene["token"]:
                break
            tokens.append(token)
            token = record["next"]
        chosen = resolve_frames(list(range(len(tokens))), frames, root / version / scene["name"])
        records = [nusc.get("sample_data", tokens[f]) for f in chosen]
        self._records = records
        poses = np.array([
            transform(**_pose(nusc.get("ego_pose", r["ego_pose_token"])))
            @ transform(**_pose(nusc.get("calibrated_sensor", r["calibrated_sensor_token"])))
            for r in records])
        start = nusc.get("sample_data", tokens[0])["timestamp"]
        timestamps = np.array([(r["timestamp"] - start) * 1e-6 for r in records])
        provenance = {
            "root": str(root.resolve()), "version": version, "scene": scene["name"], "scene_token": scene["token"],
            "channel": CHANNEL, "keyframes": int(sum(r["is_key_frame"] for r in records)),
            "pose_source": {"source": "file", "file": str(root / version / "ego_pose.json"),
                            "frame": "ego_pose @ calibrated_sensor (LiDAR -> global)"},
            "time_source": "sample_data timestamps",
            "label_rule": f"inside a box with attribute {' / '.join(MOVING_ATTRIBUTES)}",
        }
        super().__init__(scene["name"], chosen, poses, timestamps, self.policy, provenance)

    @property
    def has_labels(self) -> bool:
        return True

    def source_files(self) -> list[Path]:
        return [self.root / r["filename"] for r in self._records]

    def source_facts(self) -> dict[str, Any]:
        return {"format": self.format, "version": self.version, "channel": CHANNEL}

    def _load(self, i: int, pose: np.ndarray, timestamp: float) -> Scan:
        from nuscenes.utils.data_classes import LidarPointCloud

        record = self._records[i]
        path = self.root / record["filename"]
        if not path.is_file():
            raise DatasetError(f"{path}: sweep file is missing")
        try:
            cloud = LidarPointCloud.from_file(str(path)).points  # (4, M): x, y, z, intensity
        except ValueError as exc:
            raise DatasetError(f"{path}: not a nuScenes LiDAR file ({exc})") from None
        points = np.ascontiguousarray(cloud[:3].T, dtype=np.float32)
        # nuScenes intensity is 0..255; remission is 0..1 in every other reader (and what lmnet was trained on).
        remission = np.ascontiguousarray(cloud[3], dtype=np.float32) / np.float32(INTENSITY_MAX)
        scan = Scan(index=self.frames[i], timestamp=timestamp, points=points, remission=remission, pose=pose)
        if record["is_key_frame"]:
            scan.semantic = self._keyframe_ids(record["token"], points)
            scan.labels = self.label_policy(scan.semantic)
        else:  # a sweep between keyframes: stepped, scored as ignored
            scan.labels = np.full(len(points), IGNORE, np.int8)
        return self._drop_nonfinite(scan, path)

    def _keyframe_ids(self, token: str, points: np.ndarray) -> np.ndarray:
        from nuscenes.utils.geometry_utils import points_in_box

        ids = np.full(len(points), EXPORT_STATIC, np.uint16)
        _, boxes, _ = self.nusc.get_sample_data(token)  # boxes in the LiDAR frame
        for box in boxes:
            annotation = self.nusc.get("sample_annotation", box.token)
            names = {self.nusc.get("attribute", a)["name"] for a in annotation["attribute_tokens"]}
            if names & set(MOVING_ATTRIBUTES):
                ids[points_in_box(box, points.T.astype(np.float64))] = EXPORT_MOVING
        return ids


def _pose(record: dict[str, Any]) -> dict[str, Any]:
    return {"translation": record["translation"], "rotation": record["rotation"]}
