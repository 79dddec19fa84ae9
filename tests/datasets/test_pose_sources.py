"""Pose sources: file, identity, a poses file, the synthetic odometry, and KISS-ICP (cached)."""

import json

import numpy as np
import pytest

from mos4d_bench.datasets import DatasetError, open_sequence
from mos4d_bench.datasets.kitti_io import write_calib, write_poses
from mos4d_bench.datasets.poses import pose_columns, trajectory_error
from mos4d_bench.datasets.writer import KITTI_TR
from mos4d_bench.sim import simulate
from mos4d_bench.testing import write_toy_sequence


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MOS4D_BENCH_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """A short simulated urban drive (hdl64 at 512 azimuth steps, 20 scans, ~14 m), true poses."""
    return simulate(tmp_path_factory.mktemp("drive"), domain="urban", sensor="hdl64", n_scans=20, seed=0,
                    azimuth=512, progress=False)


def test_file_is_the_default_and_is_recorded(tmp_path):
    seq = open_sequence(write_toy_sequence(tmp_path, n_scans=3, n_points=100), "00")
    assert seq.provenance["pose_source"]["source"] == "file"
    assert seq.provenance["pose_source"]["file"].endswith("poses.txt")


def test_identity_removes_the_poses_and_pose_methods_refuse(tmp_path):
    from mos4d_bench.runner import run

    seq = open_sequence(write_toy_sequence(tmp_path, n_scans=3, n_points=100), "00", poses="identity")
    assert not seq.has_poses and seq.provenance["pose_source"]["source"] == "identity"
    np.testing.assert_array_equal(seq[1].pose, np.eye(4))
    with pytest.raises(ValueError, match="needs poses.*identity"):
        run("sceneflow", seq)


def test_a_poses_file_by_path_lidar_or_camera_frame(tmp_path):
    root = write_toy_sequence(tmp_path / "toy", n_scans=4, n_points=100)
    poses = np.tile(np.eye(4), (4, 1, 1))
    poses[:, 1, 3] = [0.0, 2.0, 4.0, 6.0]
    write_poses(tmp_path / "lidar.txt", poses)
    seq = open_sequence(root, "00", frames=(1, 3), poses=tmp_path / "lidar.txt")
    np.testing.assert_allclose(seq.poses[:, 1, 3], [2.0, 4.0])
    assert seq.provenance["pose_source"]["frame"] == "lidar"
    # The reader's own poses move along x: the replaced ones are compared with them.
    assert seq.provenance["pose_source"]["error_vs_reader"]["rpe_m"] > 0.1
    # Camera-frame poses with their calib beside them come back in the LiDAR frame.
    (tmp_path / "cam").mkdir()
    write_poses(tmp_path / "cam" / "poses.txt", KITTI_TR @ poses @ np.linalg.inv(KITTI_TR))
    write_calib(tmp_path / "cam" / "calib.txt", KITTI_TR)
    seq = open_sequence(root, "00", poses=tmp_path / "cam" / "poses.txt")
    np.testing.assert_allclose(seq.poses, poses, atol=1e-9)
    assert seq.provenance["pose_source"]["frame"].startswith("camera")


def test_unknown_pose_source_lists_the_known_ones(tmp_path):
    root = write_toy_sequence(tmp_path, n_scans=2, n_points=50)
    with pytest.raises(DatasetError, match=r"nope\.txt: no such poses file \(pose sources: file, kiss-icp, identity"):
        open_sequence(root, "00", poses=tmp_path / "nope.txt")


def test_synthetic_odometry_is_what_simulate_pose_noise_writes(tmp_path):
    params = {"domain": "urban", "sensor": "vlp16", "n_scans": 12, "seed": 3, "azimuth": 64, "progress": False}
    truth_root = simulate(tmp_path / "gt", **params)
    noisy = open_sequence(simulate(tmp_path / "odom", pose_noise=True, **params), "00", frames=(4, 12))
    seq = open_sequence(truth_root, "00", format="synthetic", frames=(4, 12), poses="odometry")
    np.testing.assert_allclose(seq.poses, noisy.poses, atol=1e-9)
    record = seq.provenance["pose_source"]
    assert record["kind"] == "odometry (--pose-noise)"
    assert record["error_vs_reader"]["ate_m"] > 0 and record["error_vs_reader"]["n_poses"] == 8


def test_kiss_icp_poses_match_the_simulator_truth_and_are_cached(drive, cache):
    truth = open_sequence(drive, "00")
    seq = open_sequence(drive, "00", poses="kiss-icp")
    record = seq.provenance["pose_source"]
    assert record["source"] == "kiss-icp" and record["version"] == "1.3.0" and not record["cached"]
    assert record["deskew"] is False and "no per-point timestamps" in record["deskew_note"]
    assert record["range_m"] == [0.0, 100.0] and record["config"]["mapping"]["voxel_size"] == 1.0
    # Same convention as Scan.pose: LiDAR -> world, here with the world at the first scan.
    np.testing.assert_allclose(seq.poses[0], np.eye(4), atol=1e-9)
    relative_truth = np.linalg.inv(truth.poses[0]) @ truth.poses
    travelled = np.linalg.norm(relative_truth[-1, :3, 3])
    drift = np.linalg.norm(seq.poses[-1, :3, 3] - relative_truth[-1, :3, 3])
    error = trajectory_error(truth.poses, seq.poses)
    # On this drive (14 m, 31k points per scan): ATE 0.12 m, RPE 0.08 m per scan, end drift < 1 m.
    assert travelled > 10 and drift < 1.0, (travelled, drift)
    assert error["ate_m"] < 0.3 and error["rpe_m"] < 0.15, error
    assert record["error_vs_reader"]["ate_m"] == pytest.approx(error["ate_m"])
    files = sorted(p.name for p in (cache / "poses").iterdir())
    assert files == [f"kiss-icp-{record['cache_key']}.json", f"kiss-icp-{record['cache_key']}.npy"]
    saved = json.loads((cache / "poses" / files[0]).read_text())
    assert saved["sequence"]["sequence"] == "00" and saved["config"] == record["config"]

    again = open_sequence(drive, "00", poses="kiss-icp")
    assert again.provenance["pose_source"]["cached"] is True
    np.testing.assert_array_equal(again.poses, seq.poses)
    # Another frame range or configuration is another key.
    part = open_sequence(drive, "00", frames=(0, 10), poses="kiss-icp")
    other = open_sequence(drive, "00", frames=(0, 10), poses="kiss-icp", kiss_icp={"data": {"max_range": 60.0}})
    keys = {record["cache_key"], *(s.provenance["pose_source"]["cache_key"] for s in (part, other))}
    assert len(keys) == 3 and other.provenance["pose_source"]["range_m"] == [0.0, 60.0]


def test_bad_kiss_icp_configuration_names_it(drive, cache):
    with pytest.raises(ValueError, match="bad KISS-ICP configuration"):
        open_sequence(drive, "00", frames=(0, 2), poses="kiss-icp", kiss_icp={"data": {"max_range": "far"}})


def test_pose_columns_of_a_cell():
    records = [{"pose_source": {"source": "kiss-icp", "version": "1.3.0", "cache_key": "abc",
                                "error_vs_reader": {"ate_m": 3.0, "rpe_m": 1.0, "n_poses": 1}}},
               {"pose_source": {"source": "kiss-icp", "version": "1.3.0", "cache_key": "def",
                                "error_vs_reader": {"ate_m": 1.0, "rpe_m": 1.0, "n_poses": 3}}}]
    cols = pose_columns(records)
    assert cols["pose_source"] == "kiss-icp 1.3.0"  # each source once: the per-sequence cache keys stay in the runs
    assert cols["pose_ate_m"] == pytest.approx(np.sqrt((9 + 3) / 4)) and cols["pose_rpe_m"] == pytest.approx(1.0)
    assert pose_columns([{"pose_source": None}]) == {"pose_source": "none", "pose_ate_m": None, "pose_rpe_m": None}


def test_kiss_icp_shows_progress_lines_when_not_on_a_terminal(drive, cache, capsys):
    from mos4d_bench.datasets.kiss_icp_poses import kiss_icp_poses

    kiss_icp_poses(open_sequence(drive, "00", frames=(0, 5)), progress=True)
    err = capsys.readouterr().err
    assert "kiss-icp poses of semantickitti 00 1/5" in err and "kiss-icp poses of semantickitti 00 5/5" in err
