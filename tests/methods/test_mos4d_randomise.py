"""4DMOS' randomised training windows: spacing, perturbations, sensors, the card, and exact resumes."""

import json

import numpy as np
import pytest
import torch

from mos4d_bench.datasets import open_sequence
from mos4d_bench.methods.mos4d.loader import ScanCache, window_sample
from mos4d_bench.methods.mos4d.randomise import DomainWindows, randomisation, randomised_window
from mos4d_bench.testing import write_toy_sequence
from mos4d_bench.training import TrainConfig, trainer
from mos4d_bench.training.randomise import Draw, Randomisation
from tests.training.toy_synthetic import write_toy_synthetic

TINY = {"n_scans": 3, "dt": 0.1, "voxel_size": 0.5, "max_range": 30, "planes": "4-4-8-8-8-8-4-4", "init_dim": 4,
        "lr": 1e-2, "samples_per_epoch": 4, "val_windows": 3, "threads": 1, "priors": "none"}
DR = {"spacings": "0.1,0.2,0.3", "range_noise": "0,0.05", "point_dropout": "0,0.3", "pose_jitter_deg": "0,0.5",
      "pose_jitter_m": "0,0.1"}


@pytest.fixture(scope="module")
def toy_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("mos4d_dr")
    for name, seed, speed in (("00", 0, 12.0), ("01", 1, 0.0), ("02", 2, 12.0)):
        write_toy_sequence(root, name, n_scans=12, n_points=1500, seed=seed, box_speed=speed)
    return root


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    write_toy_synthetic(cache)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MOS4D_BENCH_CACHE", str(cache))
        yield cache


def config(root, out, epochs=2, resume=False, fmt="semantickitti", train=("00", "01"), val=("02",), **params):
    return TrainConfig("mos4d", root, list(train), list(val), out, seed=0, epochs=epochs, resume=resume, format=fmt,
                       params={**TINY, **params})


def test_identity_randomisation_gives_the_plain_window(toy_root):
    seq, cache = open_sequence(toy_root, "00"), ScanCache()
    plain = window_sample(seq, 8, 3, 2, 30.0, True, cache)
    same = randomised_window(seq, 8, 3, 2, 30.0, True, cache, Draw(), np.random.default_rng(0))
    np.testing.assert_array_equal(plain[0], same[0])
    np.testing.assert_array_equal(plain[1], same[1])


def test_a_spacing_takes_scans_that_far_apart_with_the_methods_time_input(toy_root, tmp_path):
    domain = DomainWindows(config(toy_root, tmp_path), {**TINY, "poses": True}, Randomisation.of({"spacings": 0.3}))
    # every window must reach 2 * 3 scans back: the items start there
    assert min(end for _, end in domain.train_ends) == 6
    item = domain.train_ends.index((0, 9))
    cache = ScanCache()
    points, labels = domain.sample(item, np.random.default_rng(0), cache)
    expected = window_sample(domain.train[0], 9, 3, 3, 30.0, True, ScanCache())  # scans 3, 6, 9
    np.testing.assert_array_equal(points, expected[0])
    np.testing.assert_array_equal(labels, expected[1])
    assert sorted(i for (_, i, _) in cache._scans) == [3, 6, 9]
    assert sorted(set(points[:, 3].tolist())) == [-2.0, -1.0, 0.0]  # positions, as the method feeds at inference


def test_perturbations_move_the_past_drop_points_and_keep_labels_aligned(toy_root, tmp_path):
    seq, cache = open_sequence(toy_root, "00"), ScanCache()
    plain, plain_labels = window_sample(seq, 8, 3, 1, 30.0, True, cache)
    jittered, labels = randomised_window(seq, 8, 3, 1, 30.0, True, cache, Draw(jitter_rad=0.01, jitter_m=0.2),
                                         np.random.default_rng(0))
    current = plain[:, 3] == 0
    np.testing.assert_array_equal(jittered[current], plain[current])  # the current scan is the frame
    moved = np.linalg.norm(jittered[~current, :3] - plain[~current, :3], axis=1)
    assert moved.min() > 0 and 0.05 < np.median(moved) < 1.0
    np.testing.assert_array_equal(labels, plain_labels)
    dropped, dropped_labels = randomised_window(seq, 8, 3, 1, 30.0, True, cache, Draw(dropout=0.5),
                                                np.random.default_rng(1))
    assert abs(len(dropped) / len(plain) - 0.5) < 0.05 and len(dropped_labels) == len(dropped)
    # the kept points carry their own labels: every dropped window point is a plain window point with its label
    plain_rows = {tuple(p): lab for p, lab in zip(plain.tolist(), plain_labels.tolist())}
    assert all(plain_rows[tuple(p)] == lab for p, lab in zip(dropped.tolist(), dropped_labels.tolist()))


def test_mos4d_refuses_options_it_cannot_apply():
    with pytest.raises(ValueError, match="feeds no remission"):
        randomisation({"remission_gain": "0.5,1.5"}, poses=True)
    with pytest.raises(ValueError, match="poses=true"):
        randomisation({"pose_jitter_deg": 0.2}, poses=False)


def test_a_randomised_run_records_its_draws_and_resumes_exactly(toy_root, tmp_path):
    card = trainer("mos4d")(config(toy_root, tmp_path / "a", **DR))
    block = card["randomisation"]
    assert block["spacings_s"]["set"] == [0.1, 0.2, 0.3] and block["point_dropout"]["range"] == [0.0, 0.3]
    assert "position" in block["time_input"] and "unperturbed" in block["validation"]
    saved = json.loads((tmp_path / "a" / "best.json").read_text())
    assert saved["randomisation"] == json.loads(json.dumps(block)) and "spacings=0.1,0.2,0.3" in saved["command"]
    assert card["sittings"][0]["params"]["range_noise"] == "0,0.05"
    # A sitting that budget_s ends after its first batch, mid-epoch, then one that finishes the run.
    first = trainer("mos4d")(config(toy_root, tmp_path / "b", budget_s=1e-9, **DR))
    card_b = trainer("mos4d")(config(toy_root, tmp_path / "b", resume=True, **DR))
    assert not first["finished"] and first["steps"] == 1 and card_b["finished"] and card_b["steps"] == 8
    a = torch.load(tmp_path / "a" / "last.pt", weights_only=True)["model"]
    b = torch.load(tmp_path / "b" / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_sensors_pool_each_sensors_windows_at_its_own_rate(synthetic, tmp_path):
    p = {**TINY, "poses": True}
    cfg = config("tiny", tmp_path, fmt="synthetic", val=("08",), sensors="hdl64,hdl32", val_sensors="vlp16")
    domain = DomainWindows(cfg, p, randomisation(cfg.params, True))
    assert [s.provenance["meta"]["sensor"] for s in domain.train] == ["hdl64", "hdl64", "hdl32", "hdl32"]
    assert [s.provenance["meta"]["sensor"] for s in domain.val] == ["hdl64", "vlp16"]
    hdl32 = domain.train[2]
    assert domain.skip(hdl32) == 2 and domain.skip(domain.train[0]) == 1  # dt 0.1 s at 20 Hz: every 2nd scan
    assert min(end for k, end in domain.train_ends if k == 2) == 4
    card = trainer("mos4d")(cfg)
    assert card["finished"] and card["randomisation"]["sensors"]["train"] == ["hdl64", "hdl32"]
    assert card["randomisation"]["sensors"]["roots"]["hdl32"][0] == "tiny-urban-hdl32"
    assert card["randomisation"]["val_sensors"] == ["vlp16"]
