"""``mos4d-bench map`` and ``export-dynamicmap`` on a toy sequence: scores, files, DynamicMap's layout, bad folders."""

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.datasets import open_sequence
from mos4d_bench.maps.accumulate import world_points
from mos4d_bench.maps.dynamicmap import read_scans
from mos4d_bench.maps.io import read_pcd
from mos4d_bench.runner import run
from mos4d_bench.testing import write_toy_sequence

runner = CliRunner()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Runs with exported predictions of oracle, static and freespace on a toy sequence (a box drives past)."""
    base = tmp_path_factory.mktemp("maps")
    root = write_toy_sequence(base / "data", "00", n_scans=20, n_points=4000)
    seq = open_sequence(root, "00")
    for name in ("oracle", "static", "freespace"):
        run(name, seq, out=base / name, export_predictions=True)
    return base


def map_of(runs, name, out, *flags):
    result = runner.invoke(app, ["map", str(runs / name), "--out", str(out), *flags])
    assert result.exit_code == 0, result.output
    return json.loads((out / "map_metrics.json").read_text())


def test_oracle_keeps_the_static_map_and_removes_the_dynamic_points(runs, tmp_path):
    m = map_of(runs, "oracle", tmp_path / "oracle")
    assert m["SA"] >= 99 and m["DA"] >= 99
    assert m["n_gt_points"] == m["n_gt_static"] + m["n_gt_dynamic"] and m["n_gt_dynamic"] > 0
    assert m["n_cleaned_points"] == m["n_accumulated_points"] - m["n_dropped_as_moving"]
    assert m["match_m"] == 0.05 and m["method"]["name"] == "oracle"
    xyz, labels, _ = read_pcd(tmp_path / "oracle" / "gt_cloud.pcd")
    assert len(xyz) == m["n_gt_points"] and int(labels.sum()) == m["n_gt_dynamic"]
    assert set(np.unique(labels)) == {0.0, 1.0}
    cleaned, _, _ = read_pcd(tmp_path / "oracle" / "oracle_output.pcd")
    assert len(cleaned) == m["n_cleaned_points"]
    evaluated, gone, _ = read_pcd(tmp_path / "oracle" / "eval" / "oracle_output_exportGT.pcd")
    np.testing.assert_array_equal(evaluated, xyz)
    assert int(np.count_nonzero((gone == 1) & (labels == 1))) == m["n_dynamic_removed"]


def test_static_removes_nothing_and_aa_ha_combine_sa_and_da(runs, tmp_path):
    m = map_of(runs, "static", tmp_path / "static")
    assert m["DA"] == 0 and m["SA"] == 100 and m["AA"] == 0 and m["HA"] == 0
    assert m["n_cleaned_points"] == m["n_accumulated_points"]
    f = map_of(runs, "freespace", tmp_path / "freespace")
    assert f["AA"] == pytest.approx(math.sqrt(f["SA"] * f["DA"]))
    assert f["HA"] == pytest.approx(2 * f["SA"] * f["DA"] / (f["SA"] + f["DA"]))


def test_freespace_removes_the_boxs_trail_and_keeps_the_walls(runs, tmp_path):
    m = map_of(runs, "freespace", tmp_path / "freespace")
    assert m["DA"] > 40 and m["SA"] > 98, m


def test_voxel_grid_ply_and_dynamicmap_scans(runs, tmp_path):
    whole = map_of(runs, "oracle", tmp_path / "whole")
    out = tmp_path / "voxel"
    m = map_of(runs, "oracle", out, "--voxel", "0.2", "--ply", "--dynamicmap", "--max-range", "40")
    assert m["voxel_m"] == 0.2 and m["match_m"] == pytest.approx(0.1) and m["max_range_m"] == 40
    # Voxels holding both the box's bottom and the ground keep a point in both maps: DA a little below 100.
    assert m["n_gt_points"] < whole["n_gt_points"] and m["SA"] >= 99 and m["DA"] >= 95
    for name in ("oracle_output.ply", "gt_cloud.ply", "raw_map.pcd", "raw_map.ply"):
        assert (out / name).is_file(), name
    seq = open_sequence(runs / "data", "00")
    scans = list(read_scans(out))
    assert [frame for frame, *_ in scans] == list(seq.frames)
    for (_, xyz, intensity, pose), scan in zip(scans, seq):
        np.testing.assert_allclose(pose, scan.pose, atol=1e-9)
        inside = np.linalg.norm(scan.points, axis=1) < 40
        np.testing.assert_allclose(xyz, world_points(scan)[inside], atol=1e-4)
        assert np.array_equal(intensity == 1, scan.labels[inside] == 1)


def test_export_dynamicmap_writes_any_sequence(runs, tmp_path):
    out = tmp_path / "export"
    result = runner.invoke(app, ["export-dynamicmap", "--data", str(runs / "data"), "--sequence", "00",
                                 "--frames", "5:9", "--out", str(out)])
    assert result.exit_code == 0, result.output
    record = json.loads((out / "export.json").read_text())
    seq = open_sequence(runs / "data", "00", frames=(5, 9))
    assert record["n_scans"] == 4 and sorted(p.name for p in (out / "pcd").iterdir()) == \
        [f"{f:06d}.pcd" for f in seq.frames]
    frame, xyz, _, pose = next(read_scans(out / "pcd"))
    assert frame == 5
    np.testing.assert_allclose(pose, seq[0].pose, atol=1e-9)
    np.testing.assert_allclose(xyz, world_points(seq[0]), atol=1e-4)
    gt, labels, _ = read_pcd(out / "gt_cloud.pcd")
    assert len(gt) == record["n_gt_points"] == sum(int(np.count_nonzero(s.labels >= 0)) for s in seq)
    assert len(read_pcd(out / "raw_map.pcd")[0]) == sum(len(s) for s in seq)


def test_a_run_over_some_frames_is_reopened_over_the_same_frames(runs, tmp_path):
    seq = open_sequence(runs / "data", "00", frames=(3, 8))
    run("static", seq, out=tmp_path / "part", export_predictions=True)
    m = map_of(tmp_path, "part", tmp_path / "map")
    assert m["n_accumulated_points"] == sum(len(s) for s in seq) and m["dataset"]["frames"] == [3, 8]


def one_error_line(result, *expected):
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), result.output
    for text in expected:
        assert text in lines[0], (text, lines[0])


def test_a_folder_that_is_no_run_with_predictions_is_one_line(runs, tmp_path):
    def map_error(folder, *expected):
        one_error_line(runner.invoke(app, ["map", str(folder), "--out", str(tmp_path / "out")]), str(folder),
                       *expected)

    map_error(tmp_path / "nowhere", "no such folder")
    map_error(runs / "data", "no summary.json")
    seq = open_sequence(runs / "data", "00", frames=(0, 3))
    run("static", seq, out=tmp_path / "plain")
    map_error(tmp_path / "plain", "--export-predictions")
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "summary.json").write_text("{not json")
    map_error(broken, "not JSON")
    gone = tmp_path / "gone"
    run("static", seq, out=gone, export_predictions=True)
    (gone / "predictions" / "sequences" / "00" / "predictions" / "000001.label").unlink()
    map_error(gone, "no prediction for frame 000001")
    one_error_line(runner.invoke(app, ["map", str(runs / "static"), "--out", str(tmp_path / "o"), "--voxel", "0"]),
                   "--voxel")
