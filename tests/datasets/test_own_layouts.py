"""Users' own layouts: a pose source other than the format's makes its poses and calibration optional,
sequence folders are found as written (`0002`) or zero-padded (`8` -> `08`), and `convert --poses identity`
writes a sequence that reads back with the identity pose source."""

import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.datasets import DatasetError, open_sequence
from mos4d_bench.datasets.kitti_io import write_poses
from mos4d_bench.sim import simulate
from mos4d_bench.testing import write_toy_sequence
from tests.conftest import write_helimos

runner = CliRunner()


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("MOS4D_BENCH_CACHE", str(tmp_path / "cache"))


def strip(folder, *names):
    for name in names:
        (folder / name).unlink(missing_ok=True)


def layouts(tmp_path):
    """(format, root, sequence id, its folder) of every reader whose format carries poses (and a Tr)."""
    kitti = write_toy_sequence(tmp_path / "kitti", "00", n_scans=6, n_points=400)
    apollo = write_toy_sequence(tmp_path / "apollo", "00", n_scans=6, n_points=400)
    helimos = write_helimos(tmp_path / "helimos", sensors=("Velodyne",), n=6)
    synthetic = simulate(tmp_path / "synthetic", sensor="hdl64", n_scans=6, seed=0, azimuth=256, progress=False)
    return [("semantickitti", kitti, "00", kitti / "sequences" / "00"),
            ("apollo", apollo, "00", apollo / "sequences" / "00"),
            ("helimos", helimos, "Velodyne", helimos / "Velodyne"),
            ("synthetic", synthetic, "00", synthetic / "sequences" / "00")]


@pytest.mark.parametrize("source", ["identity", "a poses file", "kiss-icp"])
def test_every_reader_opens_without_its_own_poses_and_calib_given_another_source(tmp_path, cache, source):
    for fmt, root, name, folder in layouts(tmp_path):
        reference = open_sequence(root, name, format=fmt)
        assert reference.has_poses, fmt
        poses = source
        if source == "a poses file":  # LiDAR-frame poses elsewhere (no calib.txt beside it)
            poses = tmp_path / f"{fmt}-poses.txt"
            write_poses(poses, reference.poses)
        # With the format's poses present they are the reference the source is measured against...
        with_own = open_sequence(root, name, format=fmt, poses=str(poses))
        if source != "identity":
            assert "error_vs_reader" in with_own.provenance["pose_source"], fmt
        # ...and without them (and without calib.txt) the sequence still opens.
        strip(folder, "poses.txt", "calib.txt")
        seq = open_sequence(root, name, format=fmt, poses=str(poses))
        assert len(seq) == len(reference), fmt
        assert seq.has_poses == (source != "identity"), fmt
        assert "error_vs_reader" not in (seq.provenance["pose_source"] or {}), fmt
        if source == "a poses file":
            np.testing.assert_allclose(seq.poses, reference.poses, atol=1e-9)
        with pytest.raises(DatasetError):  # the format's own poses are still required when asked for
            open_sequence(root, name, format=fmt if fmt != "helimos" else "semantickitti")


def test_run_with_kiss_icp_on_a_sequence_without_poses_and_calib(tmp_path, cache):
    root = write_toy_sequence(tmp_path / "data", "00", n_scans=6, n_points=600)
    strip(root / "sequences" / "00", "poses.txt", "calib.txt")
    res = runner.invoke(app, ["run", "--method", "sceneflow", "--data", str(root), "--sequence", "00",
                              "--poses", "kiss-icp", "--out", str(tmp_path / "out")])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["run", "--method", "sceneflow", "--data", str(root), "--sequence", "00",
                              "--out", str(tmp_path / "out2")])
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert "poses.txt: poses file is missing" in res.output and "give --poses kiss-icp" in res.output


def test_sequence_folders_as_written_then_zero_padded_and_ambiguity_is_one_line(tmp_path):
    root = write_toy_sequence(tmp_path, "0002", n_scans=2, n_points=50)
    write_toy_sequence(tmp_path, "08", n_scans=2, n_points=50)
    assert open_sequence(root, "0002").name == "0002"
    assert open_sequence(root, "8").name == "08" and open_sequence(root, 8).name == "08"
    with pytest.raises(DatasetError, match=r"sequences/2: no such sequence folder \(nor 02; found: 0002, 08\)"):
        open_sequence(root, "2")
    write_toy_sequence(tmp_path, "8", n_scans=2, n_points=50)
    with pytest.raises(DatasetError, match="sequence '8' is ambiguous: both 8 and 08 exist"):
        open_sequence(root, "8")
    res = runner.invoke(app, ["info", str(root), "--sequence", "0002"])
    assert res.exit_code == 0, res.output


def test_convert_with_identity_poses_reads_back_as_identity(tmp_path):
    src = write_toy_sequence(tmp_path / "src", "00", n_scans=3, n_points=200)
    res = runner.invoke(app, ["convert", str(src), "--format", "semantickitti", "--source-sequence", "00",
                              "--poses", "identity", "--out", str(tmp_path / "out"), "--sequence", "05"])
    assert res.exit_code == 0, res.output
    folder = tmp_path / "out" / "sequences" / "05"
    assert (folder / "poses_source.txt").read_text().strip() == "identity"
    back = open_sequence(tmp_path / "out", "05")
    assert not back.has_poses and back.provenance["pose_source"]["source"] == "identity"
    res = runner.invoke(app, ["run", "--method", "mos4d", "--data", str(tmp_path / "out"), "--sequence", "05",
                              "--out", str(tmp_path / "run")])
    assert res.exit_code == 2 and "Traceback" not in res.output
    assert "needs poses" in res.output and "--poses kiss-icp" in res.output
    assert runner.invoke(app, ["run", "--method", "static", "--data", str(tmp_path / "out"), "--sequence", "05",
                               "--out", str(tmp_path / "run2")]).exit_code == 0
    shutil.rmtree(tmp_path / "out")
