"""MapMOS' voxel maps, its input features and its voxelization, against cases worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mos4d_bench.methods.mapmos.network import index_features, stack_input, voxelize
from mos4d_bench.methods.mapmos.voxelmap import BeliefMap, LocalMap, key_voxels, kiss_preprocess, voxel_keys


def test_voxel_keys_round_trip_and_refuse_far_voxels():
    voxels = np.array([[0, 0, 0], [-1, 2, -3], [2**20 - 1, -(2**20), 5]])
    keys = voxel_keys(voxels)
    assert (key_voxels(keys) == voxels).all()
    assert list(np.argsort(keys)) == [1, 0, 2]  # ordered by x, then y, then z
    with pytest.raises(ValueError, match="voxels from the origin"):
        voxel_keys(np.array([[2**20, 0, 0]]))


def test_a_voxel_keeps_its_first_points_up_to_the_cap_with_their_scans():
    local = LocalMap(voxel_size=1.0, max_distance=100.0, max_points_per_voxel=3)
    first = np.array([[0.1, 0.1, 0.1], [0.2, 0.2, 0.2], [5.5, 0.0, 0.0], [0.3, 0.3, 0.3], [0.4, 0.4, 0.4]])
    local.update(first, np.zeros(3), timestamp=0)
    # voxel (0,0,0) takes three of its four points, in order; voxel (5,0,0) its one
    assert len(local) == 4 and local.n_voxels == 2
    in_first = local.points[(local.points < 1).all(axis=1)]
    assert np.allclose(in_first[:, 0], [0.1, 0.2, 0.3])
    local.update(np.array([[0.9, 0.9, 0.9], [5.9, 0.5, 0.5], [5.1, 0.1, 0.1], [5.2, 0.2, 0.2]]), np.zeros(3), 7)
    # the full voxel takes nothing more; (5,0,0) takes two of the three (cap 3)
    assert len(local) == 6
    five = (local.points[:, 0] > 5)
    assert np.allclose(local.points[five, 0], [5.5, 5.9, 5.1]) and list(local.timestamps[five]) == [0, 7, 7]
    assert sorted(local.timestamps.tolist()) == [0, 0, 0, 0, 7, 7]


def test_far_voxels_are_erased_by_their_corner_not_their_points():
    local = LocalMap(voxel_size=1.0, max_distance=10.0, max_points_per_voxel=5)
    points = np.array([[9.5, 0.2, 0.2],     # voxel (9,0,0): corner 9 m away, kept
                       [10.2, 0.2, 0.2],    # voxel (10,0,0): corner exactly 10 m, erased (>=)
                       [-9.5, 0.2, 0.2],    # voxel (-10,0,0): corner 10 m although the point is 9.5 m away, erased
                       [0.5, 9.5, 0.0]])    # voxel (0,9,0): kept
    local.update(points, np.zeros(3), 0)
    assert sorted(map(tuple, np.round(local.points, 1))) == [(0.5, 9.5, 0.0), (9.5, 0.2, 0.2)]
    local.remove_far(np.array([0.0, -1.0, 0.0]))  # the sensor moved: (0,9,0)'s corner is now 10 m away
    assert np.allclose(local.points, [[9.5, 0.2, 0.2]])


def test_kiss_preprocessing_crops_strictly_and_keeps_one_point_per_half_voxel():
    points = np.array([[3.0, 0, 0],       # range 3: not > min_range, dropped
                       [3.01, 0, 0],      # kept: first of voxel floor(3.01 / 0.25) = 12
                       [3.1, 0.1, 0.1],   # same 0.25 m voxel: dropped
                       [100.0, 0, 0],     # range 100: not < max_range, dropped
                       [-3.3, 0, 0],      # kept
                       [3.26, 0, 0]])     # voxel 13: kept
    kept = kiss_preprocess(points, min_range=3.0, max_range=100.0, voxel_size=0.5)
    assert np.allclose(kept, [[3.01, 0, 0], [-3.3, 0, 0], [3.26, 0, 0]])


def test_belief_adds_the_mean_logit_of_each_update_per_voxel():
    belief = BeliefMap(voxel_size=1.0, max_distance=150.0)
    belief.update(np.array([[0.1, 0, 0], [0.9, 0.5, 0.5], [1.5, 0, 0]]), np.array([1.0, 3.0, -2.0]))
    assert np.allclose(belief.get(np.array([[0.5, 0.5, 0.5], [1.2, 0.3, 0.3], [7.0, 0, 0]])), [2.0, -2.0, 0.0])
    # one point of a new update moves the voxel by its own logit, not by a mean over all updates
    belief.update(np.array([[0.5, 0.5, 0.5], [3.5, 0, 0], [3.6, 0, 0], [3.7, 0, 0]]), np.array([-1.0, 1.0, 2.0, 6.0]))
    assert np.allclose(belief.get(np.array([[0.2, 0.2, 0.2], [3.1, 0.1, 0.1]])), [1.0, 3.0])
    voxels, values = belief.voxels()
    assert {tuple(v): x for v, x in zip(voxels.tolist(), values)} == {(0, 0, 0): 1.0, (1, 0, 0): -2.0, (3, 0, 0): 3.0}


def test_belief_forgets_far_voxels():
    belief = BeliefMap(voxel_size=0.25, max_distance=2.0)
    belief.update(np.array([[1.9, 0, 0], [0.5, 0, 0], [-1.8, 0, 0]]), np.array([1.0, 1.0, 1.0]))
    belief.remove_far(np.zeros(3))  # (-1.8) lies in voxel -8, corner -2.0: 2 m away, erased
    assert np.allclose(belief.get(np.array([[1.9, 0, 0], [0.5, 0, 0], [-1.8, 0, 0]])), [1.0, 1.0, 0.0])


def test_the_scan_index_feature_as_mapmos_normalises_it():
    assert index_features(torch.tensor([5.0, 5.0, 3.0, 1.0])).flatten().tolist() == [1.0, 1.0, 1.5, 2.0]
    assert index_features(torch.tensor([4.0, 4.0])).flatten().tolist() == [1.0, 1.0]  # one scan: all ones
    xyzt, features = stack_input(torch.zeros(2, 3), torch.ones(3, 3), 10, torch.tensor([6.0, 8.0, 9.0]))
    assert xyzt[:, 3].tolist() == [0.0, 0.0, -1.0, -1.0, -1.0]  # the scan at t = 0, the map at t = -1
    assert features.flatten().tolist() == [1.0, 1.0, 2.0, 1.5, 1.25]


def test_voxels_average_their_points_features_and_keep_scan_and_map_apart():
    xyzt = torch.tensor([[0.01, 0.01, 0.01, 0.0], [0.09, 0.05, 0.02, 0.0],   # one voxel, t = 0
                         [0.05, 0.05, 0.05, -1.0],                            # same place in the map: another voxel
                         [-0.01, 0.0, 0.0, 0.0]])                             # x voxel -1
    tensor, inverse = voxelize(xyzt, torch.tensor([1.0, 2.0, 1.75, 1.0]), 0.1)
    assert len(tensor) == 3 and inverse[0] == inverse[1] and len(set(inverse.tolist())) == 3
    assert tensor.features[inverse, 0].tolist() == [1.5, 1.5, 1.75, 1.0]
    coords = tensor.coordinates[inverse]
    assert coords[2].tolist() == [0, 0, 0, 0, -1] and coords[3].tolist() == [0, -1, 0, 0, 0]


def test_the_maps_agree_with_a_plain_transcription_of_mapmos_voxel_hash_map():
    """Random updates against a dict-of-lists transcription of VoxelHashMap's AddPoints/RemovePointsFarFromLocation
    and UpdateBelief/GetBelief."""
    rng = np.random.default_rng(3)
    local, belief = LocalMap(0.5, 6.0, 4), BeliefMap(0.25, 7.0)
    plain_map: dict[tuple, list] = {}
    plain_belief: dict[tuple, float] = {}
    for step in range(12):
        origin = np.array([0.3 * step, 0.0, 0.0])
        points = origin + rng.uniform(-6, 6, (300, 3))
        logits = rng.normal(size=300)
        local.update(points, origin, step)
        for p in points:
            block = plain_map.setdefault(tuple(np.floor(p / 0.5).astype(int)), [])
            if len(block) < 4:
                block.append((tuple(p), step))
        plain_map = {v: b for v, b in plain_map.items() if np.sum((np.array(v) * 0.5 - origin) ** 2) < 36.0}
        belief.update(points, logits)
        sums: dict[tuple, list] = {}
        for p, x in zip(points, logits):
            sums.setdefault(tuple(np.floor(p / 0.25).astype(int)), []).append(x)
        for v, xs in sums.items():
            plain_belief[v] = plain_belief.get(v, 0.0) + sum(xs) / len(xs)
        belief.remove_far(origin)
        plain_belief = {v: x for v, x in plain_belief.items() if np.sum((np.array(v) * 0.25 - origin) ** 2) < 49.0}
        assert (np.diff(local.keys) >= 0).all() and (np.diff(belief.keys) > 0).all()
    ours = sorted((tuple(p), int(t)) for p, t in zip(local.points, local.timestamps))
    assert ours == sorted(x for block in plain_map.values() for x in block)
    voxels, values = belief.voxels()
    assert {tuple(v) for v in voxels.tolist()} == set(plain_belief)
    assert np.allclose([plain_belief[tuple(v)] for v in voxels.tolist()], values, rtol=0, atol=1e-12)
