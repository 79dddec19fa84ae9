"""suites/helimos-v1.toml runs with --data ROOT on a release-shaped fixture (cross-sensor protocol)."""

from pathlib import Path

from conftest import write_helimos

from mos4d_bench.suites import expand_cells, load_suite, parse_suite, run_suite

SUITE = Path(__file__).resolve().parents[2] / "suites" / "helimos-v1.toml"


def test_helimos_suite_trains_on_velodyne_and_tests_every_sensor(tmp_path, monkeypatch):
    monkeypatch.setenv("MOS4D_BENCH_CACHE", str(tmp_path / "cache"))
    root = write_helimos(tmp_path / "helimos", sensors=("Velodyne", "Ouster", "Aeva", "Avia"), with_poses=False)
    suite = load_suite(SUITE)
    assert suite.train["mos4d-helimos-velodyne"].train == ["Velodyne/train"]
    cells = expand_cells(suite, tmp_path / "out", data=root)
    assert {c.dataset.poses for c in cells} == {"kiss-icp"}
    table = suite.to_dict()
    table["methods"] = [m for m in table["methods"] if m["name"] in ("static", "oracle")]
    board = run_suite(parse_suite(table), tmp_path / "out", data=root)
    assert list(board["status"]) == ["ok", "ok"], board.get("error")
    oracle = board[board["cell"] == "oracle"].iloc[0]
    assert oracle["iou_final"] == 1.0 and oracle["n_scans"] == 4 * 6
    assert oracle["pose_source"].startswith("kiss-icp 1.3.0")
    assert len(list((tmp_path / "cache" / "poses").glob("*.npy"))) == 4  # once per sensor, shared by the cells


def test_helimos_models_train_with_the_suites_pose_source():
    from mos4d_bench.suites.models import command, train_config

    section = load_suite(SUITE).train["mos4d-helimos-velodyne"]
    assert train_config(section).poses == "kiss-icp"
    assert "--format helimos --poses kiss-icp" in command(section) and "--train Velodyne/train" in command(section)
