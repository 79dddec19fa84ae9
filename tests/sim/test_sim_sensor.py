"""Sensor profiles: HDL-64E geometry, VLP-16, and a full-resolution scan's point count."""

import numpy as np
import pytest

from mos4d_bench.sim.raycast import EmbreeCaster
from mos4d_bench.sim.sensor import PROFILES, sensor_profile
from mos4d_bench.sim.world import World


def test_hdl64_has_kittis_two_blocks_of_beams():
    from mos4d_bench.realism.published import load_published

    blocks = load_published()["sensor"]["blocks"]
    p = PROFILES["hdl64"]
    el = np.array(p.elevations_deg)
    assert p.n_beams == 64
    for block, beams in (("upper", el[:32]), ("lower", el[32:])):
        b = blocks[block]
        assert beams[0] == pytest.approx(b["top"]) and beams[-1] == pytest.approx(b["bottom"])
        assert -np.diff(beams) == pytest.approx(np.full(31, b["spacing"]), abs=1e-3)
    assert p.azimuth == 2048 and p.max_range == 120.0 and p.scan_period == 0.1 and p.range_noise == 0.02
    # The upper block's lasers sit above the lower block's; every laser has its own gain.
    offsets, gains = np.array(p.beam_offset_z), np.array(p.beam_gain)
    assert offsets[:32].min() > offsets[32:].max() + 0.05
    assert 0.05 < gains.std() < 0.3 and len(set(gains.tolist())) > 50


def test_near_points_of_the_top_beams_rise_above_their_elevation():
    w = World("urban", "hdl64", n_scans=3, seed=0, azimuth=512)
    el = []
    for k in range(3):
        pts = w.render(k).points
        near = np.linalg.norm(pts, axis=1) < 6
        el.append(np.degrees(np.arctan2(pts[near, 2], np.hypot(pts[near, 0], pts[near, 1]))))
    assert np.concatenate(el).max() > 2.5  # above the top beam's +2 deg: the laser's height shows


def test_the_ego_body_hides_the_lowest_beams_ahead_and_behind():
    from mos4d_bench.sim.ego import body_mask

    p = sensor_profile("hdl64", azimuth=360)
    blocked = body_mask(p.ray_directions(), p.ray_offsets_z(), 1.73).reshape(64, 360)
    ahead = 180  # azimuth runs clockwise from the rear: the middle column looks forward
    steep = np.array(p.elevations_deg) < -13.0
    assert not blocked[~steep].any()  # only the steepest beams can reach the car
    assert blocked[-1, ahead] and blocked[-1, 0]  # the hood ahead, the tailgate behind
    assert not blocked[-1, ahead - 90] and not blocked[-1, ahead + 90]  # the sides pass over the roof
    assert 0.03 < blocked.mean() < 0.15


def test_vlp16_and_os128():
    v = PROFILES["vlp16"]
    assert v.n_beams == 16 and max(v.elevations_deg) == 15.0 and min(v.elevations_deg) == -15.0
    assert PROFILES["os128"].n_beams == 128


def test_hdl32_is_nuscenes_roof_sensor_and_its_scans_are_nuscenes_sized(tmp_path):
    p = PROFILES["hdl32"]
    el = np.array(p.elevations_deg)
    assert p.n_beams == 32 and el[0] == pytest.approx(10.67) and el[-1] == pytest.approx(-30.67)
    np.testing.assert_allclose(np.diff(el), -4 / 3, atol=1e-3)
    assert p.scan_period == 0.05 and p.mount_height == 1.84 and p.azimuth == 1080
    w = World("urban", "hdl32", n_scans=2, seed=0)
    assert w.sensor_height == 1.84 and w.times[1] == pytest.approx(0.05)
    scan = w.render(0)
    points = scan.points
    assert 20_000 < len(points) <= 32 * 1080  # nuScenes keyframes hold ~34.7k points
    elevation = np.degrees(np.arctan2(points[:, 2], np.linalg.norm(points[:, :2], axis=1)))
    assert elevation.min() > -31.5 and elevation.max() < 11.5
    # the road near the car lies 1.84 m below the sensor
    road = (np.linalg.norm(points[:, :2], axis=1) < 8) & (scan.semantic == 40)
    assert road.sum() > 100 and np.median(points[road, 2]) == pytest.approx(-1.84, abs=0.1)


def test_ray_directions_are_unit_and_configurable():
    p = sensor_profile("hdl64", azimuth=128)
    d = p.ray_directions()
    assert d.shape == (64 * 128, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    with pytest.raises(ValueError, match="unknown sensor"):
        sensor_profile("hdl16")


def test_full_resolution_hdl64_scan_is_kitti_sized():
    w = World("urban", "hdl64", n_scans=1, seed=0)
    n = len(w.render(0).points)
    assert 100_000 < n <= 64 * 2048  # SemanticKITTI scans hold about 120k points


def test_embree_finds_the_nearest_face():
    v = np.array([[5, -1, -1], [5, 1, -1], [5, 0, 1], [9, -1, -1], [9, 1, -1], [9, 0, 1]], np.float32)
    f = np.array([[0, 1, 2], [3, 4, 5]], np.int32)
    hits = EmbreeCaster(v, f).cast(np.zeros((2, 3), np.float32), np.array([[1, 0, 0], [0, 1, 0]], np.float32), 100.0)
    assert hits.t[0] == pytest.approx(5.0) and hits.face[0] == 0
    assert np.isinf(hits.t[1]) and hits.face[1] == -1


def test_warp_agrees_with_embree():
    pytest.importorskip("warp")
    from mos4d_bench.sim.raycast import WarpCaster

    w = World("urban", "vlp16", n_scans=1, seed=0, azimuth=64)
    pose = w.poses[0]
    dirs = (w._dirs @ pose[:3, :3].T.astype(np.float32)).astype(np.float32)
    origins = np.ascontiguousarray(np.broadcast_to(pose[:3, 3].astype(np.float32), dirs.shape))
    a = EmbreeCaster(w.scene.vertices, w.scene.faces).cast(origins, dirs, 100.0)
    b = WarpCaster(w.scene.vertices, w.scene.faces, device="cpu").cast(origins, dirs, 100.0)
    both = np.isfinite(a.t) & np.isfinite(b.t)
    assert both.mean() > 0.9 * np.isfinite(a.t).mean()
    np.testing.assert_allclose(a.t[both], b.t[both], atol=2e-3)
