"""The nuScenes reader through the devkit, on a tiny dataset written in the devkit's table schema."""

import numpy as np
import pytest
from conftest import write_nuscenes

from mos4d_bench.datasets import DatasetError, open_sequence
from mos4d_bench.types import IGNORE, MOVING, STATIC

pytest.importorskip("nuscenes", reason="nuscenes-devkit: pip install --no-deps nuscenes-devkit==1.2.0")


def test_sweeps_poses_times_and_box_labels(tmp_path):
    truth = write_nuscenes(tmp_path)
    seq = open_sequence(tmp_path, "scene-0001", format="nuscenes")
    assert len(seq) == 5 and seq.has_labels and seq.provenance["keyframes"] == 2
    np.testing.assert_allclose(seq.poses, np.array(truth["poses"]), atol=1e-9)
    np.testing.assert_allclose(seq.timestamps, [0.0, 0.05, 0.1, 0.15, 0.2])
    for i, scan in enumerate(seq):
        world = (scan.pose @ np.c_[scan.points, np.ones(len(scan))].T).T[:, :3]
        np.testing.assert_allclose(world, truth["world"][i], atol=1e-4)
        # The files' intensities (0..100 here, of nuScenes' 0..255) become remission 0..1 like every reader's.
        assert scan.remission.min() >= 0.0 and 0.2 < scan.remission.max() <= 100 / 255 + 1e-6
        if truth["keyframe"][i]:
            expected = np.where(truth["mover"][i], MOVING, STATIC)
            np.testing.assert_array_equal(scan.labels, expected)  # the parked car's points are static
            assert set(np.unique(scan.semantic)) == {9, 251}
        else:
            assert (scan.labels == IGNORE).all()


def test_unknown_version_and_scene_list_what_exists(tmp_path):
    write_nuscenes(tmp_path)
    with pytest.raises(DatasetError, match=r"v1\.0-trainval: no such nuScenes version \(versions there: v1\.0-mini\)"):
        open_sequence(tmp_path, "scene-0001", format="nuscenes", version="v1.0-trainval")
    with pytest.raises(DatasetError, match=r"no scene 'scene-9999' \(scenes: scene-0001\)"):
        open_sequence(tmp_path, "scene-9999", format="nuscenes")


def test_convert_then_read_back_the_same_labels(tmp_path):
    from typer.testing import CliRunner

    from mos4d_bench.cli import app

    write_nuscenes(tmp_path / "nus")
    res = CliRunner().invoke(app, ["convert", str(tmp_path / "nus"), "-f", "nuscenes",
                                   "--source-sequence", "scene-0001", "-o", str(tmp_path / "kitti"), "-s", "00"])
    assert res.exit_code == 0, res.output
    src = open_sequence(tmp_path / "nus", "scene-0001", format="nuscenes")
    back = open_sequence(tmp_path / "kitti", "00")
    for a, b in zip(src, back):
        np.testing.assert_array_equal(a.labels, b.labels)
        np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_allclose(back.poses, src.poses, atol=1e-9)
