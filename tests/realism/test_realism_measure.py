"""Realism statistics on scans whose answers are known by construction."""

import numpy as np
import pytest

from mos4d_bench.realism.measure import RealismAccumulator, measure
from mos4d_bench.types import Scan


def pose_at(x: float) -> np.ndarray:
    p = np.eye(4)
    p[0, 3] = x
    return p


def scene(k: int, mover_x: float, with_labels: bool = True) -> Scan:
    """100 ground points at 3 m (-1.7 m), 300 wall points at 15 m, a 50-point mover at 8 m (instance 7)."""
    rng = np.random.default_rng(k)
    ground = np.c_[np.full(100, 3.0), rng.uniform(-0.4, 0.4, 100), rng.normal(-1.7, 0.02, 100)]
    wall = np.c_[np.full(300, 15.0), rng.uniform(-2, 2, 300), rng.uniform(-1.5, 2.0, 300)]
    mover = np.c_[mover_x + rng.uniform(-0.5, 0.5, 50), rng.uniform(-0.5, 0.5, 50), rng.uniform(-1.5, 0.0, 50)]
    pts = np.vstack([ground, wall, mover]).astype(np.float32)
    semantic = np.r_[np.full(100, 40), np.full(300, 50), np.full(50, 252)].astype(np.uint16)
    instance = np.r_[np.zeros(400), np.full(50, 7)].astype(np.uint16)
    remission = np.r_[np.full(100, 0.2), np.full(300, 0.4), np.full(50, 0.1)].astype(np.float32)
    labels = (semantic > 250).astype(np.int8) if with_labels else None
    return Scan(k, 0.1 * k, pts, pose_at(0.5 * k), remission=remission, labels=labels,
                semantic=semantic if with_labels else None, instance=instance if with_labels else None)


def test_geometry_remission_and_classes():
    s = measure([[scene(k, 8.0 + 0.1 * k) for k in range(5)]])
    assert s["scans"] == 5 and s["points_per_scan"]["mean"] == 450
    assert s["range"]["share"]["0-5"] == pytest.approx(100 / 450, abs=1e-3)
    assert s["range"]["share"]["10-20"] == pytest.approx(300 / 450, abs=1e-3)
    assert s["height"]["p05"] == pytest.approx(-1.7, abs=0.03)
    assert s["remission"]["p50"] == pytest.approx(0.4, abs=0.01)
    assert s["remission"]["by_class"]["road"]["p50"] == pytest.approx(0.2, abs=0.01)
    # moving-car folds into car: the class mix does not repeat the moving share
    expect = {"building": 300 / 450, "road": 100 / 450, "car": 50 / 450}
    assert s["classes"]["folded"] == {k: pytest.approx(v, abs=1e-4) for k, v in expect.items()}
    assert s["classes"]["shares"]["moving-car"] == pytest.approx(50 / 450, abs=1e-4)
    assert s["ground"]["p50"] == pytest.approx(-1.7, abs=0.02)
    assert 0.005 < s["ground"]["cell_std_median"] < 0.04  # 2 cm noise in 1 m cells
    assert s["elevation"]["max"] == pytest.approx(np.degrees(np.arctan2(2.0, 15.0)), abs=0.3)


def test_movers_speeds_from_centroids_and_ego_from_poses():
    # The mover moves 0.1 m per scan in the sensor frame while the sensor moves 0.5 m: 6 m/s in the world.
    s = measure([[scene(k, 8.0 + 0.1 * k) for k in range(6)]])
    m = s["moving"]
    assert m["share_of_labelled"] == pytest.approx(50 / 450, abs=1e-4)
    assert m["movers_per_scan"] == 1 and m["points_per_scan"] == 50
    assert m["speed"]["source"].startswith("instance centroids")
    assert m["speed"]["p50"] == pytest.approx(6.0, abs=0.8)  # centroid of 50 random points jitters a little
    assert s["ego"]["speed_mean"] == pytest.approx(5.0) and s["ego"]["stop_share"] == 0.0


def test_simulator_speeds_win_over_centroids_and_a_standing_ego():
    scans = []
    for k in range(4):
        sc = scene(k, 8.0)
        sc.pose = np.eye(4)  # standing
        sc.extras = {"speed": np.where(sc.semantic > 250, 1.2, 0.0).astype(np.float32)}
        scans.append(sc)
    s = measure([scans])
    assert s["moving"]["speed"]["p50"] == pytest.approx(1.2) and s["moving"]["speed"]["slow_share"] == 1.0
    assert s["ego"]["stop_share"] == 1.0


def test_labels_without_instance_ids_cannot_count_movers():
    scans = []
    for k in range(3):
        sc = scene(k, 8.0 + 0.1 * k)
        sc.instance = np.zeros(len(sc.points), np.uint16)  # a .label written without instance ids
        scans.append(sc)
    m = measure([scans])["moving"]
    assert m["share_of_labelled"] == pytest.approx(50 / 450, abs=1e-4)  # what the labels can give
    assert m["movers_per_scan"] is None and m["scans_with_movers"] is None and m["speed"] is None


def test_mos_only_labels_have_no_class_mix():
    scans = []
    for k in range(3):
        sc = scene(k, 8.0 + 0.1 * k)
        sc.semantic = np.where(sc.semantic > 250, 251, 9).astype(np.uint16)  # LiDAR-MOS's 9 / 251 labels
        scans.append(sc)
    s = measure([scans])
    assert s["classes"] is None and s["ground"] is None and s["remission"]["by_class"] is None
    assert s["moving"]["share_of_labelled"] == pytest.approx(50 / 450, abs=1e-4)


def test_unlabelled_data_has_no_label_statistics():
    s = measure([[scene(k, 8.0, with_labels=False) for k in range(3)]])
    assert s["classes"] is None and s["moving"] is None and s["ground"] is None
    assert s["remission"]["by_class"] is None
    assert s["height"]["p50"] is not None


def test_no_ego_speed_across_a_sequence_boundary():
    acc = RealismAccumulator()
    for start in (0.0, 1000.0):  # two sequences far apart
        acc.new_sequence()
        for k in range(3):
            sc = scene(k, 8.0)
            sc.pose = pose_at(start + 0.5 * k)
            acc.add(sc)
    assert acc.summary()["ego"]["speed_max"] == pytest.approx(5.0)
