"""The free-space baseline: hits and misses of a voxel map, online labels, and revisions of earlier scans."""

import numpy as np
import pytest

from mos4d_bench.baselines.freespace import FreeSpaceMethod, VoxelRing, ray_samples
from mos4d_bench.datasets import open_sequence
from mos4d_bench.method import SequenceInfo, make_method
from mos4d_bench.runner import run
from mos4d_bench.testing import write_toy_sequence

INFO = SequenceInfo(name="hand", n_scans=8, scan_period=0.1, has_poses=True)


def wall(x: float = 10.0) -> np.ndarray:
    """A wall of points across the x axis, 1 m above the ground the method never sees."""
    y, z = np.meshgrid(np.linspace(-3, 3, 31), np.linspace(-1, 1, 11))
    return np.c_[np.full(y.size, x), y.ravel(), z.ravel()]


def observation(points: np.ndarray, index: int) -> dict:
    return {"points": np.c_[points, np.zeros(len(points))].astype(np.float32), "pose": np.eye(4),
            "timestamp": index * 0.1, "scan_index": index}


def test_rays_stop_before_their_end_and_hits_win_over_misses():
    samples = np.concatenate(list(ray_samples(np.zeros(3), np.array([[2.0, 0, 0], [0, 1.0, 0]]), 0.2, 0.4)))
    assert len(samples) == 8 + 3 and samples[:, 0].max() < 1.6
    grid = VoxelRing(0.5, 16, 8)
    cell, tag = grid.address(np.array([[1.2, 0, 0], [3.2, 0, 0]]))
    grid.insert((cell[:1], tag[:1]), (cell, tag))  # the first voxel is hit and passed in the same scan
    held, hits, misses = grid.counts(cell, tag)
    assert held.all() and hits.tolist() == [1, 0] and misses.tolist() == [0, 1]
    far, far_tag = grid.address(np.array([[3.2 + 16.0, 0, 0]]))  # the same cell, a window (16 m) away
    assert far[0] == cell[1] and far_tag[0] != tag[1]
    grid.insert((far, far_tag), (far[:0], far_tag[:0]))
    assert grid.counts(cell, tag)[0].tolist() == [True, False]  # the first voxel is forgotten


def test_a_voxel_later_passed_through_makes_the_earlier_points_moving():
    method = FreeSpaceMethod(horizon=3, ground_tolerance=0)
    method.reset(INFO)
    person = np.array([[5.0, 0.1, 0.1], [5.05, -0.1, 0.0]])
    first = method.step(observation(np.vstack([wall(), person]), 0))
    assert not first.scores.any() and not first.revisions  # nothing was known to be free
    outputs = [method.step(observation(wall(), i)) for i in range(1, 4)]  # the person left; rays reach the wall
    assert [sorted(o.revisions) for o in outputs] == [[], [], [0]]
    revised = outputs[-1].revisions[0]
    assert revised[-2:].tolist() == [1.0, 1.0] and not revised[:-2].any()  # the wall stays static
    back = method.step(observation(np.vstack([wall(), person]), 4))  # the person returns into free space
    assert back.scores[-2:].tolist() == [1.0, 1.0] and not back.scores[:-2].any()
    assert set(method.flush()) == {2, 3, 4}


@pytest.mark.parametrize("min_pass, moving", [(2, 1.0), (3, 0.0)])
def test_a_voxel_must_be_passed_min_pass_times_and_an_online_method_revises_nothing(min_pass, moving):
    method = FreeSpaceMethod(horizon=0, min_pass=min_pass, ground_tolerance=0)
    method.reset(INFO)
    for i in (0, 1):  # two scans pass through (5, 0, 0) on their way to the wall
        assert not method.step(observation(wall(), i)).revisions
    out = method.step(observation(np.vstack([wall(), [[5.0, 0.1, 0.1]]]), 2))
    assert out.scores[-1] == moving and not out.scores[:-1].any() and not out.revisions
    assert method.flush() == {}


def test_through_the_env_final_labels_beat_online_ones_on_a_passing_box(tmp_path):
    seq = open_sequence(write_toy_sequence(tmp_path, n_scans=16, n_points=3000), "00")
    summary = run("freespace", seq)
    assert summary["method"]["horizon"] == 10 and summary["method"]["params"]["voxel"] == 0.4
    assert summary["iou_final"] > summary["iou_online"] > 0.2
    assert summary["precision"] > 0.8


@pytest.mark.parametrize("bad", ["voxel=0", "p_hit=0.4", "min_pass=0", "horizon=-1", "margin=-1"])
def test_bad_parameters_are_named(bad):
    with pytest.raises(ValueError, match="freespace"):
        make_method(f"freespace:{bad}")
