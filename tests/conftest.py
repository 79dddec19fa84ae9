"""Fixtures shared across test folders, and the skip of ``cuda`` tests without a GPU."""

import os
from pathlib import Path

import numpy as np
import pytest
import torch


@pytest.fixture(scope="module")
def one_thread():
    """Tiny tensors: one thread avoids OpenMP hand-offs that dominate on a busy machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def minkowski_reference():
    """Loader of MinkowskiEngine's reference outputs (``shared/reference`` beside the checkout,
    or ``$MOS4D_REFERENCE_DIR``); skips when they are absent."""
    env = os.environ.get("MOS4D_REFERENCE_DIR")
    folder = Path(env) if env else Path(__file__).resolve().parents[1].parent / "shared" / "reference"

    def load(name: str):
        path = folder / name
        if not path.exists():
            pytest.skip(f"MinkowskiEngine reference {name} not found at {path} (set MOS4D_REFERENCE_DIR)")
        return np.load(path)

    return load


# ---------------------------------------------------------------- ROS bags written by rosbags' own writers

CLOUD_DTYPE = np.dtype({"names": ["intensity", "x", "y", "z", "ring", "t"],
                        "formats": ["<f4", "<f4", "<f4", "<f4", "<u2", "<u4"],
                        "offsets": [0, 8, 12, 16, 20, 24], "itemsize": 32})  # fields out of order, padded


def cloud_message(typestore, ros1: bool, points, intensity, stamp_ns: int, frame_id="lidar", fields=None):
    """A sensor_msgs/PointCloud2 (height 1) holding ``points`` in :data:`CLOUD_DTYPE`'s layout."""
    types = typestore.types
    records = np.zeros(len(points), CLOUD_DTYPE)
    records["x"], records["y"], records["z"] = points[:, 0], points[:, 1], points[:, 2]
    records["intensity"], records["ring"] = intensity, np.arange(len(points)) % 64
    records["t"] = np.linspace(0, 99_000_000, len(points)).astype(np.uint32)  # ns into the sweep
    kinds = {"<f4": 7, "<u2": 4, "<u4": 6}
    names = fields or CLOUD_DTYPE.names
    point_fields = [types["sensor_msgs/msg/PointField"](name=n, offset=CLOUD_DTYPE.fields[n][1],
                                                        datatype=kinds[CLOUD_DTYPE.fields[n][0].str], count=1)
                    for n in names]
    stamp = types["builtin_interfaces/msg/Time"](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
    header_args = {"seq": 0} if ros1 else {}
    header = types["std_msgs/msg/Header"](**header_args, stamp=stamp, frame_id=frame_id)
    return types["sensor_msgs/msg/PointCloud2"](
        header=header, height=1, width=len(points), fields=point_fields, is_bigendian=False,
        point_step=CLOUD_DTYPE.itemsize, row_step=CLOUD_DTYPE.itemsize * len(points),
        data=np.frombuffer(records.tobytes(), np.uint8), is_dense=True)


def write_cloud_bag(path, kind: str, scans, topic: str = "/points", others: dict | None = None, fields=None):
    """Write ``scans`` [(points (M,3), intensity (M,), t_s)] as PointCloud2 on ``topic``.

    Args:
        kind: ``ros1`` (a .bag), ``ros2`` (a sqlite3 bag folder), ``ros2-mcap`` (an MCAP bag folder)
            or ``mcap`` (the bare .mcap file of such a folder, moved to ``path``).
        others: more topics, name -> ``"cloud"`` (the same clouds again) or ``"string"`` (std_msgs/String).
        fields: the PointCloud2 field names to declare (default: all), e.g. to leave out ``z``.
    """
    import shutil
    from pathlib import Path

    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ros1 = kind == "ros1"
    typestore = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.SQLITE3 if kind == "ros2" else StoragePlugin.MCAP
        writer = Writer(path.with_suffix("") if kind == "mcap" else path, version=9, storage_plugin=plugin)
    serialize = typestore.serialize_ros1 if ros1 else typestore.serialize_cdr
    with writer:
        topics = {topic: "cloud", **(others or {})}
        msgtypes = {name: CLOUD if what == "cloud" else "std_msgs/msg/String" for name, what in topics.items()}
        conns = {name: writer.add_connection(name, msgtype, typestore=typestore) for name, msgtype in msgtypes.items()}
        for points, intensity, t in scans:
            stamp_ns = int(round((1_700_000_000.0 + t) * 1e9))
            for name, what in topics.items():
                if what == "cloud":
                    msg = cloud_message(typestore, ros1, points, intensity, stamp_ns, fields=fields)
                    writer.write(conns[name], stamp_ns, serialize(msg, CLOUD))
                else:
                    msg = typestore.types["std_msgs/msg/String"](data="hello")
                    writer.write(conns[name], stamp_ns, serialize(msg, "std_msgs/msg/String"))
    if kind == "mcap":
        folder = path.with_suffix("")
        shutil.move(str(next(folder.glob("*.mcap"))), path)
        shutil.rmtree(folder)
    return path


CLOUD = "sensor_msgs/msg/PointCloud2"


# ---------------------------------------------------------------- HeLiMOS, written with numpy alone

HELIMOS_TR = np.array([[0.0, -1.0, 0.0, 0.1], [0.0, 0.0, -1.0, 0.2], [1.0, 0.0, 0.0, 0.3], [0.0, 0.0, 0.0, 1.0]])


def write_helimos(root, sensors=("Velodyne", "Ouster"), n=6, with_poses=True):
    """ROOT/{train,val,test}.txt and ROOT/<Sensor>/{velodyne,labels,calib.txt[,poses.txt]} as the release has them."""
    rng = np.random.default_rng(0)
    root.mkdir(parents=True, exist_ok=True)
    (root / "train.txt").write_text("0\n1\n2\n")
    (root / "val.txt").write_text("3\n")
    (root / "test.txt").write_text("4 5\n")
    for k, sensor in enumerate(sensors):
        folder = root / sensor
        (folder / "velodyne").mkdir(parents=True)
        (folder / "labels").mkdir()
        for f in range(n):
            m = 50 + 10 * k + f
            rng.normal(size=(m, 4)).astype("<f4").tofile(folder / "velodyne" / f"{f:06d}.bin")
            semantic = np.where(np.arange(m) % 5 == 0, 252, 40).astype("<u4")
            semantic[:3] = 0
            (semantic | (7 << 16)).astype("<u4").tofile(folder / "labels" / f"{f:06d}.label")
        tr = " ".join(f"{v:.12e}" for v in HELIMOS_TR[:3].ravel())
        (folder / "calib.txt").write_text(f"calib_time: 15-Aug-2023 12:00:00\nTr: {tr}\n")
        if with_poses:
            lines = []
            for f in range(n):
                lidar = np.eye(4)
                lidar[0, 3] = f * 1.5
                cam = HELIMOS_TR @ lidar @ np.linalg.inv(HELIMOS_TR)
                lines.append(" ".join(f"{v:.12e}" for v in cam[:3].ravel()))
            (folder / "poses.txt").write_text("\n".join(lines) + "\n")
    return root


# ---------------------------------------------------------------- nuScenes, in the devkit's table schema

def _yaw_quaternion(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]  # w, x, y, z


def write_nuscenes(root, version="v1.0-mini", scene="scene-0001"):
    """A tiny nuScenes: one scene, keyframes 0 and 3 with sweeps 1, 2, 4 between/after, two annotated cars.

    Car ``mover`` (vehicle.moving) drives along +y past the ego; car ``parked`` (vehicle.parked) stands.
    Returns the expected facts: the LiDAR->world poses, and per sweep the points' world coordinates.
    """
    import json
    from pathlib import Path

    from PIL import Image

    root = Path(root)
    tables = root / version
    tables.mkdir(parents=True)
    (root / "maps").mkdir()
    Image.new("L", (4, 4)).save(root / "maps" / "map.png")
    rng = np.random.default_rng(5)
    calib_t, calib_yaw = [0.9, 0.1, 1.8], np.pi / 2  # LiDAR on the roof, turned 90 degrees
    kinds = [True, False, False, True, False]
    t0 = 1_533_000_000_000_000
    sd, ego, samples, truth = [], [], [], {"poses": [], "world": [], "mover": [], "parked": []}

    def mat(t, yaw):
        m = np.eye(4)
        m[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        m[:3, 3] = t
        return m

    calib = mat(calib_t, calib_yaw)
    annotations, sample_tokens = [], []
    for k, key in enumerate(kinds):
        ts = t0 + k * 50_000  # 20 Hz sweeps
        ego_t, ego_yaw = [10.0 + 0.5 * k, 5.0, 0.0], 0.1
        ego.append({"token": f"ego{k}", "timestamp": ts, "translation": ego_t, "rotation": _yaw_quaternion(ego_yaw)})
        lidar = mat(ego_t, ego_yaw) @ calib
        mover, parked = np.array([14.0 + 0.5 * k, 8.0 + 0.4 * k, 0.8]), np.array([9.0, 12.0, 0.8])
        ground = np.c_[rng.uniform(0, 30, (400, 2)), np.full(400, -0.3)]  # below the boxes
        inside_m = mover + rng.uniform(-0.8, 0.8, (60, 3)) * [1.0, 2.0, 0.7]
        inside_p = parked + rng.uniform(-0.8, 0.8, (40, 3)) * [1.0, 2.0, 0.7]
        world = np.vstack([ground, inside_m, inside_p])
        sensor = (np.linalg.inv(lidar) @ np.c_[world, np.ones(len(world))].T).T[:, :3]
        name = f"{'samples' if key else 'sweeps'}/LIDAR_TOP/f{k}.pcd.bin"
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        np.c_[sensor, rng.uniform(0, 100, len(sensor)), np.zeros(len(sensor))].astype(np.float32).tofile(root / name)
        if key:
            sample_tokens.append((f"s{k}", ts))
            for inst, centre, attr in (("mover", mover, "a_moving"), ("parked", parked, "a_parked")):
                annotations.append({"token": f"ann-{inst}-{k}", "sample_token": f"s{k}", "instance_token": inst,
                                    "visibility_token": "4", "attribute_tokens": [attr], "translation": list(centre),
                                    "size": [2.0, 4.5, 1.6], "rotation": _yaw_quaternion(np.pi / 2),
                                    "prev": "", "next": "", "num_lidar_pts": 50, "num_radar_pts": 0})
        owner = f"s{k}" if key else "s3"  # sweeps belong to the next keyframe's sample (the last: to s3)
        sd.append({"token": f"sd{k}", "sample_token": owner, "ego_pose_token": f"ego{k}",
                   "calibrated_sensor_token": "cs", "timestamp": ts, "fileformat": "pcd", "is_key_frame": key,
                   "height": 0, "width": 0,
                   "filename": name, "prev": f"sd{k - 1}" if k else "", "next": f"sd{k + 1}" if k < 4 else ""})
        truth["poses"].append(lidar)
        truth["world"].append(world)
        truth["mover"].append(np.r_[np.zeros(400, bool), np.ones(60, bool), np.zeros(40, bool)])
    for i, (token, ts) in enumerate(sample_tokens):
        samples.append({"token": token, "timestamp": ts, "scene_token": "sc",
                        "prev": sample_tokens[i - 1][0] if i else "",
                        "next": sample_tokens[i + 1][0] if i + 1 < len(sample_tokens) else ""})
    content = {
        "category": [{"token": "car", "name": "vehicle.car", "description": ""}],
        "attribute": [{"token": "a_moving", "name": "vehicle.moving", "description": ""},
                      {"token": "a_parked", "name": "vehicle.parked", "description": ""}],
        "visibility": [{"token": "4", "level": "v80-100", "description": ""}],
        "instance": [{"token": i, "category_token": "car", "nbr_annotations": 2, "first_annotation_token": f"ann-{i}-0",
                      "last_annotation_token": f"ann-{i}-3"} for i in ("mover", "parked")],
        "sensor": [{"token": "lidar", "channel": "LIDAR_TOP", "modality": "lidar"}],
        "calibrated_sensor": [{"token": "cs", "sensor_token": "lidar", "translation": calib_t,
                               "rotation": _yaw_quaternion(calib_yaw), "camera_intrinsic": []}],
        "ego_pose": ego,
        "log": [{"token": "log", "logfile": "", "vehicle": "n015", "date_captured": "2018-07-24",
                 "location": "boston"}],
        "scene": [{"token": "sc", "log_token": "log", "nbr_samples": 2, "first_sample_token": "s0",
                   "last_sample_token": "s3", "name": scene, "description": "fixture"}],
        "sample": samples, "sample_data": sd, "sample_annotation": annotations,
        "map": [{"token": "map", "log_tokens": ["log"], "category": "semantic_prior", "filename": "maps/map.png"}],
    }
    for name, table in content.items():
        (tables / f"{name}.json").write_text(json.dumps(table))
    truth["keyframe"] = kinds
    return truth
@pytest.fixture(params=["fused", "projection", "pairs"])
def conv_path(request, monkeypatch):
    """Run a test once with each of the sparse engine's CPU convolution paths forced: the fused compiled
    one (skipped, saying so, where it cannot be built) and the two pure-torch ones (its reference)."""
    from mos4d_bench.sparse import functional, fused_conv

    fused = request.param == "fused"
    if fused and not fused_conv.available():
        pytest.skip("the fused CPU convolution is unavailable here (no C++ compiler, or MOS4D_SPARSE_FUSED=0)")
    monkeypatch.setattr(functional, "use_fused", lambda *args: fused and fused_conv.supports(*args))
    monkeypatch.setattr(functional, "use_pairs", lambda *args: request.param == "pairs")
    return request.param


def pytest_collection_modifyitems(config, items):
    """Tests marked ``cuda`` skip, saying so, where torch sees no GPU."""
    if torch.cuda.is_available():
        return
    skip = pytest.mark.skip(reason="needs a CUDA GPU (torch.cuda.is_available() is False)")
    for item in items:
        if "cuda" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def exact_cuda():
    """CUDA matmuls and convolutions in full float32 (no TF32), so that GPU and CPU results agree to ~1e-5."""
    matmul, cudnn = torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32
    torch.backends.cuda.matmul.allow_tf32 = torch.backends.cudnn.allow_tf32 = False
    yield torch.device("cuda")
    torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = matmul, cudnn
