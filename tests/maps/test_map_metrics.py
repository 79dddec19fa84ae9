"""DynamicMap_Benchmark's map scores, voxel grid and PCD files, on points small enough to check by hand."""

import math

import numpy as np
import pytest

from mos4d_bench.maps.io import pose_to_viewpoint, read_pcd, viewpoint_to_pose, write_pcd, write_ply
from mos4d_bench.maps.metrics import map_scores, removed, removed_where_dropped, voxel_downsample


def test_a_ground_truth_point_without_a_cleaned_point_near_is_removed():
    gt = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
    cleaned = np.array([[0.03, 0, 0], [2.2, 0, 0]])
    assert removed(gt, cleaned, 0.05).tolist() == [False, True, True]
    assert removed(gt, cleaned, 0.25).tolist() == [False, True, False]
    assert removed(gt, np.zeros((0, 3)), 0.05).all()  # an empty map removed everything


def test_looking_up_only_the_dropped_points_gives_dynamicmaps_flags():
    """A kept point is in the cleaned map itself; the dropped ones look up only the cleaned points near them."""
    rng = np.random.default_rng(0)
    for trial in range(30):
        n = int(rng.integers(1, 2000))
        scale = rng.choice([0.3, 3.0, 40.0])
        gt = (rng.random((n, 3)) * scale + rng.choice([0.0, -1e4])).astype(np.float32)
        dropped = rng.random(n) < rng.random()
        extra = (rng.random((int(rng.integers(0, 300)), 3)) * scale).astype(np.float32)  # ignored points kept
        cleaned = np.concatenate([gt[~dropped], extra])
        for match in (0.05, 0.2, 1.0):
            expected = removed(gt, cleaned, match)
            assert removed_where_dropped(gt, dropped, cleaned, match).tolist() == expected.tolist(), (trial, match)
    gt = np.array([[0, 0, 0], [5, 0, 0]], np.float32)
    assert removed_where_dropped(gt, [True, True], np.zeros((0, 3)), 0.05).tolist() == [True, True]  # all dropped
    assert removed_where_dropped(gt, [False, False], gt, 0.05).tolist() == [False, False]  # all kept


def test_scores_follow_dynamicmap_definitions():
    labels = np.array([0, 0, 0, 0, 1, 1])
    gone = np.array([False, False, False, True, True, False])
    s = map_scores(labels, gone)
    assert s["SA"] == pytest.approx(75.0) and s["DA"] == pytest.approx(50.0)
    assert s["AA"] == pytest.approx(math.sqrt(75.0 * 50.0))
    assert s["HA"] == pytest.approx(2 * 75.0 * 50.0 / 125.0)
    assert (s["n_gt_static"], s["n_gt_dynamic"], s["n_static_kept"], s["n_dynamic_removed"]) == (4, 2, 3, 1)
    keep_all = map_scores(labels, np.zeros(6, bool))
    assert keep_all["DA"] == 0 and keep_all["AA"] == 0 and keep_all["HA"] == 0
    no_dynamic = map_scores(np.zeros(3), np.zeros(3, bool))
    assert no_dynamic["SA"] == 100 and no_dynamic["DA"] is None and no_dynamic["AA"] is None


def test_voxel_grid_keeps_centroids_and_the_nearest_points_label():
    xyz = np.array([[0.1, 0.1, 0.1], [0.3, 0.1, 0.1], [0.35, 0.1, 0.1], [1.1, 0.1, 0.1]])
    labels = np.array([0, 1, 1, 0])
    centroids, means, nearest = voxel_downsample(xyz, 0.5, values={"r": np.array([1.0, 2, 3, 4])}, labels=labels)
    order = np.argsort(centroids[:, 0])
    np.testing.assert_allclose(centroids[order, 0], [0.25, 1.1], atol=1e-6)
    np.testing.assert_allclose(means["r"][order], [2.0, 4.0])
    assert nearest[order].tolist() == [1, 0]  # 0.25 is nearest to the point at 0.3, labelled 1


def test_pcd_round_trip_keeps_points_intensity_and_viewpoint(tmp_path):
    rng = np.random.default_rng(0)
    xyz = rng.normal(size=(50, 3)).astype(np.float32)
    intensity = (rng.random(50) > 0.5).astype(np.float32)
    pose = np.eye(4)
    angle = 0.7
    pose[:3, :3] = [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]]
    pose[:3, 3] = [123.456789, -7.25, 1.5]
    viewpoint = pose_to_viewpoint(pose)
    assert viewpoint[3] == pytest.approx(math.cos(angle / 2))  # tx ty tz qw qx qy qz
    write_pcd(tmp_path / "a.pcd", xyz, intensity, viewpoint)
    header = (tmp_path / "a.pcd").read_bytes().split(b"DATA")[0].decode()
    assert "FIELDS x y z intensity" in header and "VIEWPOINT 123.456789 -7.25 1.5" in header
    back, values, view = read_pcd(tmp_path / "a.pcd")
    np.testing.assert_array_equal(back, xyz)
    np.testing.assert_array_equal(values, intensity)
    np.testing.assert_allclose(viewpoint_to_pose(view), pose, atol=1e-12)
    plyfile = pytest.importorskip("plyfile")
    write_ply(tmp_path / "a.ply", xyz, intensity)
    vertex = plyfile.PlyData.read(str(tmp_path / "a.ply"))["vertex"]
    np.testing.assert_array_equal(vertex["intensity"], intensity)
