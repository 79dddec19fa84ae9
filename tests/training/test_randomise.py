"""The randomisation options of the trainers: parsing, each perturbation's effect, spacings, sensor roots, the card."""

import numpy as np
import pytest

from mos4d_bench.training.randomise import Draw, Randomisation, reachable_gaps, rotation, sensor_root


def cloud(n=20000, seed=0):
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(-30, 30, (n, 3)).astype(np.float32)
    return xyz, rng.uniform(0, 1, n).astype(np.float32)


def test_everything_is_off_unless_given():
    dr = Randomisation.of({"n_scans": 5, "dropout": 0.1, "sensors": None, "spacings": "none"})
    assert not dr.on and not dr.perturbs
    xyz, rem = cloud(100)
    keep, out, out_rem = dr.draw(np.random.default_rng(0)).points(xyz, np.random.default_rng(0), rem)
    assert keep is None and out is xyz and out_rem is rem  # the identity touches nothing
    pose = np.eye(4)
    assert Draw().pose(pose, np.random.default_rng(0)) is pose


def test_options_parse_lists_ranges_and_refuse_nonsense():
    dr = Randomisation.of({"sensors": "hdl64,vlp16", "spacings": [0.1, 0.5], "range_noise": "0,0.03",
                           "point_dropout": 0.2, "remission_offset": "[-0.1, 0.1]"})
    assert dr.sensors == ("hdl64", "vlp16") and dr.spacings == (0.1, 0.5)
    assert dr.range_noise == (0.0, 0.03) and dr.point_dropout == (0.2, 0.2) and dr.remission_offset == (-0.1, 0.1)
    for bad in ({"sensors": "hdl64,velodyne"}, {"point_dropout": 1.0}, {"range_noise": "0.1,0"},
                {"spacings": "0,0.1"}, {"remission_gain": "-1,1"}, {"pose_jitter_m": "1,2,3"}):
        with pytest.raises(ValueError):
            Randomisation.of(bad)


def test_remission_gain_and_offset_change_remission_as_asked():
    xyz, rem = cloud()
    _, out, out_rem = Draw(gain=1.5, offset=-0.1).points(xyz, np.random.default_rng(0), rem)
    np.testing.assert_allclose(out_rem, np.clip(1.5 * rem - 0.1, 0, 1), atol=1e-6)
    assert out is xyz  # remission alone moves no point


def test_point_dropout_drops_the_share_asked():
    xyz, rem = cloud(50000)
    keep, out, out_rem = Draw(dropout=0.3).points(xyz, np.random.default_rng(1), rem)
    assert abs(1 - keep.mean() - 0.3) < 0.01
    np.testing.assert_array_equal(out, xyz[keep])
    np.testing.assert_array_equal(out_rem, rem[keep])


def test_range_noise_moves_points_along_their_rays():
    xyz, _ = cloud(50000)
    _, out, _ = Draw(noise_m=0.05).points(xyz, np.random.default_rng(2))
    r, r2 = np.linalg.norm(xyz, axis=1), np.linalg.norm(out, axis=1)
    np.testing.assert_allclose(out / r2[:, None], xyz / r[:, None], atol=1e-5)  # same directions
    assert abs(np.std(r2 - r) - 0.05) < 0.002 and abs(np.mean(r2 - r)) < 0.002


def test_pose_jitter_is_a_small_rigid_motion_of_the_size_asked():
    rng = np.random.default_rng(3)
    draw = Draw(jitter_rad=np.radians(0.5), jitter_m=0.1)
    pose = np.eye(4)
    pose[:3, 3] = [10, 5, 0]
    moved = [draw.pose(pose, rng) for _ in range(2000)]
    for m in moved[:5]:
        np.testing.assert_allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-12)
    shifts = np.array([m[:3, 3] - pose[:3, 3] for m in moved])
    angles = np.array([np.degrees(np.arccos(np.clip((np.trace(m[:3, :3]) - 1) / 2, -1, 1))) for m in moved])
    assert abs(shifts.std() - 0.1) < 0.01
    # the angle of a rotation vector with N(0, s) per axis has mean s * sqrt(8 / pi)
    assert abs(angles.mean() - 0.5 * np.sqrt(8 / np.pi)) < 0.05
    np.testing.assert_allclose(rotation(np.array([0, 0, np.pi / 2])) @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_magnitudes_are_drawn_per_sample_within_their_ranges():
    dr = Randomisation.of({"remission_gain": "0.5,1.5", "range_noise": 0.02, "point_dropout": "0,0.4"})
    rng = np.random.default_rng(4)
    draws = [dr.draw(rng) for _ in range(500)]
    gains = np.array([d.gain for d in draws])
    assert 0.5 <= gains.min() < 0.6 and 1.4 < gains.max() <= 1.5
    assert {d.noise_m for d in draws} == {0.02} and max(d.dropout for d in draws) <= 0.4
    assert all(d.jitter_rad == 0 and d.offset == 0 for d in draws)


def test_spacings_become_gaps_of_each_scan_period():
    assert reachable_gaps((0.1, 0.2, 0.3, 0.4, 0.5), 0.1) == [1, 2, 3, 4, 5]
    assert reachable_gaps((0.1, 0.2, 0.5), 0.05) == [2, 4, 10]  # the synthetic HDL-32E: 20 Hz
    assert reachable_gaps((0.1, 0.15), 0.1) == [1]  # 1.5 scans is no spacing a 10 Hz sequence has
    dr = Randomisation.of({"spacings": "0.1,0.1,0.3"})
    rng = np.random.default_rng(5)
    picks = [dr.spacing(0.1, rng) for _ in range(3000)]
    assert set(picks) == {1, 3} and abs(np.mean(np.array(picks) == 1) - 2 / 3) < 0.03  # repeats weigh
    assert {dr.spacing(0.1, rng, fits=lambda g: g < 2) for _ in range(20)} == {1}
    with pytest.raises(ValueError, match="none of the spacings"):
        dr.spacing(0.1, rng, fits=lambda g: False)


def test_sensor_roots_keep_domain_and_preset():
    assert sensor_root("default", "synthetic", "vlp16") == "urban-vlp16"
    assert sensor_root("tiny-park-hdl64", "synthetic", "os128") == "tiny-park-os128"
    assert sensor_root("tiny", "synthetic", "hdl32") == "tiny-urban-hdl32"
    with pytest.raises(ValueError, match="synthetic"):
        sensor_root("default", "semantickitti", "vlp16")


def test_the_card_block_says_what_was_drawn_from_what():
    dr = Randomisation.of({"sensors": "hdl64,vlp16", "spacings": "0.1,0.5", "pose_jitter_deg": "0,0.2",
                           "remission_gain": 1.2})
    block = dr.record({"hdl64": ["urban-hdl64"]}, note="x")
    assert block["sensors"]["train"] == ["hdl64", "vlp16"] and block["spacings_s"]["set"] == [0.1, 0.5]
    assert block["pose_jitter_deg"]["range"] == [0.0, 0.2] and block["pose_jitter_deg"]["draw"] == "uniform"
    assert block["remission_gain"]["draw"] == "fixed" and "range_noise" not in block and block["note"] == "x"
