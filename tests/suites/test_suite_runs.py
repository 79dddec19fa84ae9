"""Suites: TOML with include and grid, failure isolation, resume, leaderboards, results.load."""

import itertools
import json

import numpy as np
import pytest

from mos4d_bench import results
from mos4d_bench.method import METHODS, Method
from mos4d_bench.suites import SuiteError, expand_cells, load_suite, parse_suite, run_suite
from mos4d_bench.suites import cells as suites_runner
from mos4d_bench.testing import write_toy_sequence
from mos4d_bench.types import StepOutput

BASE = """
name = "base"
version = 1
[dataset]
format = "semantickitti"
root = "{root}"
sequences = ["00", "01"]
frames = [0, 4]
[evaluation]
max_range = 40.0
[[methods]]
name = "static"
"""

CHILD = """
include = "base.toml"
name = "child"
version = 2
[evaluation]
min_range = 1.0
[[methods]]
name = "random"
params = {{ seed = 1 }}
grid = {{ p = [0.1, 0.9] }}
[[methods]]
name = "oracle"
[[methods]]
name = "random"
label = "bad-p"
params = {{ p = 7.0 }}
[[methods]]
name = "{crashy}"
[[methods]]
name = "nan-scores"
"""


class Crashy(Method):
    name = "crashy"

    def step(self, obs):
        if int(obs["scan_index"]) == 2:
            raise RuntimeError("boom at scan 2")
        return StepOutput(np.zeros(len(obs["points"])))


class NanScores(Method):
    name = "nan-scores"

    def step(self, obs):
        return StepOutput(np.full(len(obs["points"]), np.nan))


@pytest.fixture
def suite_file(tmp_path, monkeypatch):
    root = tmp_path / "data"
    write_toy_sequence(root, "00", n_scans=5, n_points=300)
    write_toy_sequence(root, "01", n_scans=5, n_points=250, seed=4)
    monkeypatch.setitem(METHODS, "crashy", f"{__name__}:Crashy")
    monkeypatch.setitem(METHODS, "nan-scores", f"{__name__}:NanScores")
    (tmp_path / "base.toml").write_text(BASE.format(root=root))
    (tmp_path / "child.toml").write_text(CHILD.format(crashy="crashy"))
    return tmp_path / "child.toml"


def test_include_overrides_keys_and_grid_expands(suite_file, tmp_path):
    suite = load_suite(suite_file)
    assert suite.name == "child" and suite.version == 2
    assert suite.evaluation.to_dict() == {"max_range": 40.0, "min_range": 1.0}
    assert suite.dataset.sequences == ["00", "01"]
    cells = expand_cells(suite, tmp_path / "out")
    assert [c.id for c in cells] == ["random_p=0.1", "random_p=0.9", "oracle", "bad-p", "crashy", "nan-scores"]
    assert cells[1].params == {"seed": 1, "p": 0.9}


def test_failed_cells_are_isolated_and_resume_skips_finished_cells(suite_file, tmp_path, monkeypatch):
    out = tmp_path / "out"
    board = run_suite(suite_file, out)
    status = dict(zip(board["cell"], board["status"]))
    assert status == {"random_p=0.1": "ok", "random_p=0.9": "ok", "oracle": "ok", "bad-p": "failed", "crashy": "failed",
                      "nan-scores": "failed"}
    assert list(board["cell"][:3]) == ["oracle", "random_p=0.9", "random_p=0.1"]  # sorted by final IoU
    assert board.loc[board["cell"] == "oracle", "oracle"].item()
    error = json.loads((out / "crashy" / "error.json").read_text())
    assert "boom at scan 2" in error["error"] and "Traceback" in error["traceback"]
    assert "p must lie in [0, 1]" in json.loads((out / "bad-p" / "error.json").read_text())["error"]
    bad_output = json.loads((out / "nan-scores" / "error.json").read_text())["error"]
    assert bad_output.startswith("MethodOutputError: method 'nan-scores', scan 0: scores contain")
    md = (out / "leaderboard.md").read_text()
    assert "oracle (oracle)" in md and "failed" in md
    assert (out / "leaderboard.csv").is_file() and (out / "leaderboard.png").is_file()

    summary = json.loads((out / "random_p=0.1" / "summary.json").read_text())
    per_seq = [json.loads((out / "random_p=0.1" / f"seq_{s}" / "summary.json").read_text()) for s in ("00", "01")]
    assert summary["tp"] == sum(s["tp"] for s in per_seq) and summary["n_scans"] == 8
    # CPU time per step over both sequences: the steps-weighted mean of theirs (a median does not merge).
    row = board.set_index("cell").loc["random_p=0.1"]
    want = sum(s["cpu_ms_mean"] * s["n_scans"] for s in per_seq) / 8
    assert row["cpu_ms_mean"] == pytest.approx(want, rel=1e-12) and row["cpu_ms_mean"] > 0
    assert summary["evaluation"]["min_range"] == 1.0

    # Resume: only the failed cells run again; finished ones are not touched.
    mtime = (out / "oracle" / "summary.json").stat().st_mtime_ns
    ran = []
    real = suites_runner.run_cell
    monkeypatch.setattr(suites_runner, "run_cell", lambda cell, **kw: ran.append(cell.id) or real(cell, **kw))
    board2 = run_suite(suite_file, out)
    assert ran == ["bad-p", "crashy", "nan-scores"]
    assert (out / "oracle" / "summary.json").stat().st_mtime_ns == mtime
    assert list(board2["iou_final"][:3]) == list(board["iou_final"][:3])

    df = results.load(out)
    cells = df[df["level"] == "cell"]
    assert set(cells["method"]) == {"random", "oracle"} and len(cells) == 3
    assert len(df[df["level"] == "sequence"]) == 6


def test_suite_errors_name_the_problem(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nversion = 1\ncolour = 3\n[dataset]\nsequences=["00"]\n[[methods]]\nname="static"\n')
    with pytest.raises(SuiteError, match="unknown keys \\['colour'\\]"):
        load_suite(bad)
    bad.write_text('name = "x"\nversion = 1\n[dataset]\nsequences=["00"]\n')
    with pytest.raises(SuiteError, match="no \\[\\[methods\\]\\]"):
        load_suite(bad)
    loop = tmp_path / "loop.toml"
    loop.write_text('include = "loop.toml"\nname = "x"\n')
    with pytest.raises(SuiteError, match="include cycle"):
        load_suite(loop)


def test_shipped_smoke_suite_runs_on_a_given_root(tmp_path):
    from mos4d_bench.suites import suites_dir

    root = write_toy_sequence(tmp_path / "data", n_scans=4, n_points=200)
    board = run_suite(suites_dir() / "smoke-v1.toml", tmp_path / "out", data=root)
    assert (board["status"] == "ok").all() and board.loc[0, "cell"] == "oracle"


def test_cells_outside_a_part_are_not_run_not_failed(suite_file, tmp_path):
    # Processes sharing --out each run a part (--cells): the others' cells are waiting, not failed.
    board = run_suite(suite_file, tmp_path / "out", only=["oracle", "bad-p"]).set_index("cell")
    assert board.loc["oracle", "status"] == "ok" and board.loc["bad-p", "status"] == "failed"
    assert board.loc["random_p=0.1", "status"] == "not run" and not isinstance(board.loc["random_p=0.1", "error"], str)
    assert not (tmp_path / "out" / "random_p=0.1").exists()


def test_a_cell_records_the_commit_its_process_started_at_not_the_one_it_finished_at(suite_file, tmp_path,
                                                                                        monkeypatch):
    commits = itertools.chain(["aaaa111"], itertools.repeat("bbbb222"))
    monkeypatch.setattr(suites_runner, "git_commit", lambda: next(commits))
    suites_runner.started_commit.cache_clear()
    real = suites_runner.run

    def run_across_a_commit(*args, **kwargs):  # someone commits while the cell runs
        suites_runner.git_commit()
        return real(*args, **kwargs)

    monkeypatch.setattr(suites_runner, "run", run_across_a_commit)
    try:
        board = run_suite(suite_file, tmp_path / "out", only=["oracle"]).set_index("cell")
    finally:
        suites_runner.started_commit.cache_clear()
    assert board.loc["oracle", "commit"] == "aaaa111"


def test_a_process_pool_runs_every_sequence_as_a_task_and_gives_the_in_process_results(tmp_path):
    # jobs > 1: one task per sequence, so one long cell spreads over the pool; the numbers cannot change.
    root = tmp_path / "data"
    write_toy_sequence(root, "00", n_scans=5, n_points=300)
    write_toy_sequence(root, "01", n_scans=4, n_points=250, seed=4)
    suite = parse_suite({
        "name": "pool", "version": 1, "dataset": {"root": str(root), "sequences": ["00", "01"]},
        "evaluation": {"max_range": 40.0},
        "methods": [{"name": "static"}, {"name": "random", "params": {"seed": 1}, "grid": {"p": [0.1, 0.9]}},
                    {"name": "oracle"}, {"name": "random", "label": "bad-p", "params": {"p": 7.0}},
                    {"name": "predictions", "label": "only-01", "params": {"dir": str(tmp_path / "pred")}}]})
    for scan in sorted((root / "sequences" / "01" / "velodyne").glob("*.bin")):  # labels for 01, none for 00
        folder = tmp_path / "pred" / "sequences" / "01" / "predictions"
        folder.mkdir(parents=True, exist_ok=True)
        n = len(np.fromfile(scan, dtype=np.float32)) // 4
        np.full(n, 9, dtype=np.uint32).tofile(folder / f"{scan.stem}.label")
    same = ["cell", "iou_final", "iou_online", "precision", "recall", "n_scans", "status"]
    here = run_suite(suite, tmp_path / "here").sort_values("cell").reset_index(drop=True)
    pool = run_suite(suite, tmp_path / "pool", jobs=2).sort_values("cell").reset_index(drop=True)
    assert here[same].equals(pool[same]) and (pool["status"] == "ok").sum() == 4
    assert list(pool.loc[pool["status"] != "ok", "cell"]) == ["bad-p", "only-01"]
    error = json.loads((tmp_path / "pool" / "bad-p" / "error.json").read_text())["error"]
    assert "p must lie in [0, 1]" in error
    # Its sequences are tasks of their own: 00 failed (no predictions) and 01 still ran, in the pool only.
    assert pool.set_index("cell").loc["only-01", "status"] == "failed"
    assert (tmp_path / "pool" / "only-01" / "seq_01" / "summary.json").is_file()
    assert not (tmp_path / "here" / "only-01" / "seq_01" / "summary.json").exists()
    # A cell missing one sequence resumes at that sequence only.
    cell = tmp_path / "pool" / "random_p=0.9"
    kept = (cell / "seq_00" / "summary.json").stat().st_mtime_ns
    (cell / "seq_01" / "summary.json").unlink()
    (cell / "summary.json").unlink()
    again = run_suite(suite, tmp_path / "pool", jobs=2).sort_values("cell").reset_index(drop=True)
    assert again[same].equals(pool[same]) and (cell / "seq_01" / "summary.json").is_file()
    assert (cell / "seq_00" / "summary.json").stat().st_mtime_ns == kept


def test_a_split_that_grows_runs_only_its_new_sequences(tmp_path):
    # A suite whose `sequences` are extended (a test split grown for narrower intervals) keeps the
    # finished sequences of every cell: they read their own sequence only. The cell is summed again.
    root = tmp_path / "data"
    write_toy_sequence(root, "00", n_scans=5, n_points=300)
    write_toy_sequence(root, "01", n_scans=4, n_points=250, seed=4)

    def suite(sequences, version=1):
        return parse_suite({"name": "grow", "version": version, "dataset": {"root": str(root), "sequences": sequences},
                            "evaluation": {"max_range": 40.0},
                            "methods": [{"name": "oracle"}, {"name": "random", "params": {"seed": 1, "p": 0.3}}]})

    same = ["cell", "iou_final", "iou_online", "precision", "recall", "n_scans", "status"]
    first = run_suite(suite(["00"]), tmp_path / "out").set_index("cell")
    assert (first["n_scans"] == 5).all()
    kept = {c: (tmp_path / "out" / c / "seq_00" / "summary.json").stat().st_mtime_ns for c in first.index}
    grown = run_suite(suite(["00", "01"]), tmp_path / "out").sort_values("cell").reset_index(drop=True)
    fresh = run_suite(suite(["00", "01"]), tmp_path / "fresh").sort_values("cell").reset_index(drop=True)
    assert grown[same].equals(fresh[same]) and (grown["n_scans"] == 9).all()
    for cell, mtime in kept.items():  # 00 was not run again; 01 was
        assert (tmp_path / "out" / cell / "seq_00" / "summary.json").stat().st_mtime_ns == mtime
        assert (tmp_path / "out" / cell / "seq_01" / "summary.json").is_file()
    # A new version of the suite given the old run folder's sequences runs only what is new to it.
    import shutil
    shutil.copytree(tmp_path / "out", tmp_path / "v2")
    again = run_suite(suite(["00", "01"], version=2), tmp_path / "v2").sort_values("cell").reset_index(drop=True)
    assert again[same].equals(fresh[same])
    assert (tmp_path / "v2" / "oracle" / "seq_00" / "summary.json").stat().st_mtime_ns == kept["oracle"]
    # Other settings still count: a sequence of another range or another data root runs again.
    other = parse_suite({"name": "grow", "version": 1, "dataset": {"root": str(root), "sequences": ["00", "01"]},
                         "evaluation": {"max_range": 20.0}, "methods": [{"name": "oracle"}]})
    run_suite(other, tmp_path / "out")
    assert (tmp_path / "out" / "oracle" / "seq_00" / "summary.json").stat().st_mtime_ns != kept["oracle"]
