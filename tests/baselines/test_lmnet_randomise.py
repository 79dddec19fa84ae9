"""lmnet's randomised training samples: made from the points as the caches are, spacing, remission, sensors,
the card, and exact resumes."""

import json

import numpy as np
import pytest
import torch

from mos4d_bench.baselines.lmnet.randomise import DomainInputs, grouped_loss
from mos4d_bench.baselines.lmnet.train import DEFAULTS, bce, options
from mos4d_bench.baselines.range_image.data import cache_sequence
from mos4d_bench.baselines.range_image.residuals import ResidualHistory
from mos4d_bench.testing import write_toy_sequence
from mos4d_bench.training import TrainConfig, trainer
from mos4d_bench.training.randomise import Randomisation
from tests.training.toy_synthetic import write_toy_synthetic

TINY = {"H": 16, "W": 128, "fov_up": 15.0, "fov_down": -15.0, "n_residuals": 2, "widths": "8-8-16", "crop": 64,
        "lr": 1e-2, "pos_weight": 3.0, "val_stride": 1, "point_eval": False, "batch": 2, "threads": 1}
DR = {"spacings": "0.1,0.3", "remission_gain": "0.5,1.5", "remission_offset": "-0.05,0.05",
      "range_noise": "0,0.05", "point_dropout": "0,0.3", "pose_jitter_deg": "0,0.5", "pose_jitter_m": "0,0.1"}


@pytest.fixture(scope="module")
def toy_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("lmnet_dr")
    for name, seed, speed in (("00", 0, 15.0), ("01", 1, 0.0), ("02", 2, 15.0)):
        write_toy_sequence(root, name, n_scans=10, n_points=2000, seed=seed, box_speed=speed)
    return root


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    write_toy_synthetic(cache, sensors=("hdl64", "vlp16"))
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MOS4D_BENCH_CACHE", str(cache))
        yield cache


def config(root, out, epochs=2, resume=False, fmt="semantickitti", val=("02",), params=TINY, **extra):
    return TrainConfig("lmnet", root, ["00", "01"], list(val), out, seed=0, epochs=epochs, resume=resume, format=fmt,
                       params={**params, **extra})


def domain(root, out, **dr):
    cfg = config(root, out, **dr)
    return DomainInputs(cfg, options(cfg.params), Randomisation.of(cfg.params)), cfg


def test_unrandomised_samples_are_the_cached_inputs(toy_root, tmp_path):
    inputs, _ = domain(toy_root, tmp_path, spacings=0.1)
    seq, proj = inputs.train[0], inputs.train_projections[0]
    cached = cache_sequence(seq, proj, 2, tmp_path / "cache", 1, 2.0, 50.0)
    for item in (0, 1, 5):
        x, y = inputs.inputs(item)
        np.testing.assert_array_equal(x, cached.inputs[item])
        np.testing.assert_array_equal(y, cached.labels[item])


def test_a_spacing_compares_with_scans_that_far_back(toy_root, tmp_path):
    inputs, _ = domain(toy_root, tmp_path, spacings=0.3)
    seq, proj = inputs.train[0], inputs.train_projections[0]
    x, _ = inputs.inputs(inputs.items.index((0, 7)), np.random.default_rng(0))
    history = ResidualHistory(proj, 2, 2.0, 50.0)
    for i in (1, 4):  # residual 0 against scan 4, residual 1 against scan 1
        history.push(seq[i].points4(), seq[i].pose)
    _, residuals = history.push(seq[7].points4(), seq[7].pose)
    np.testing.assert_array_equal(x[5:], residuals.astype(np.float16))
    assert np.abs(x[5:] - inputs.inputs(inputs.items.index((0, 7)))[0][5:]).max() > 0  # not the 0.1 s ones


def test_remission_gain_and_offset_reach_the_remission_channel(toy_root, tmp_path):
    inputs, _ = domain(toy_root, tmp_path, remission_gain=2.0, remission_offset=-0.1)
    plain, _ = inputs.inputs(3)
    gained, _ = inputs.inputs(3, np.random.default_rng(0))
    valid = plain[0] > 0
    np.testing.assert_array_equal(gained[:4], plain[:4])  # ranges, coordinates and residuals untouched
    np.testing.assert_array_equal(gained[5:], plain[5:])
    expected = np.clip(2.0 * plain[4][valid].astype(np.float32) - 0.1, 0, 1).astype(np.float16)
    np.testing.assert_allclose(gained[4][valid].astype(np.float32), expected.astype(np.float32), atol=2e-3)


def test_dropout_and_pose_jitter_change_the_inputs(toy_root, tmp_path):
    inputs, _ = domain(toy_root, tmp_path, point_dropout=0.5, pose_jitter_m=0.5)
    plain, plain_y = inputs.inputs(6)
    x, y = inputs.inputs(6, np.random.default_rng(1))
    assert 0.3 < (y >= 0).sum() / (plain_y >= 0).sum() < 0.8  # half the points: fewer pixels filled
    assert not np.array_equal(x[5:], plain[5:])


def test_a_randomised_run_records_its_draws_and_resumes_exactly(toy_root, tmp_path):
    card = trainer("lmnet")(config(toy_root, tmp_path / "a", **DR))
    block = card["randomisation"]
    assert block["remission_gain"]["range"] == [0.5, 1.5] and block["spacings_s"]["set"] == [0.1, 0.3]
    assert "pos_weight as given" in block["statistics"] and block["geometry"]
    assert json.loads((tmp_path / "a" / "best.json").read_text())["randomisation"] == json.loads(json.dumps(block))
    first = trainer("lmnet")(config(toy_root, tmp_path / "b", budget_s=1e-9, **DR))
    card_b = trainer("lmnet")(config(toy_root, tmp_path / "b", resume=True, **DR))
    assert not first["finished"] and card_b["finished"] and card_b["steps"] == card["steps"] == 20
    a = torch.load(tmp_path / "a" / "last.pt", weights_only=True)["model"]
    b = torch.load(tmp_path / "b" / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_options_off_leave_the_recorded_options_as_they_were():
    assert not Randomisation.of(options(dict(TINY))).on  # the network's dropout is no point dropout
    assert set(options({})) == set(DEFAULTS)
    with pytest.raises(ValueError, match="unknown lmnet"):
        options({"sensor": "vlp16"})


def test_sensors_are_projected_each_with_its_own_geometry(synthetic, tmp_path):
    params = {k: v for k, v in TINY.items() if k not in ("H", "W", "fov_up", "fov_down")}
    cfg = config("tiny", tmp_path / "run", fmt="synthetic", val=("08",), params=params, sensors="hdl64,vlp16",
                 val_sensors="vlp16", samples_per_epoch=4)
    inputs = DomainInputs(cfg, options(cfg.params), Randomisation.of(cfg.params))
    assert [p.H for p in inputs.train_projections] == [64, 64, 16, 16] and inputs.base.H == 64
    groups = inputs.batch(np.array([0, 15, 30]), _identity(), 64, np.random.default_rng(0))
    assert sorted(x.shape[-2] for x, _ in groups) == [16, 64] and sum(len(x) for x, _ in groups) == 3
    model = torch.nn.Conv2d(7, 1, 3, padding=1)
    mixed = grouped_loss(model, groups, 1.0, bce)
    flat = [(x[i:i + 1], y[i:i + 1]) for x, y in groups for i in range(len(x))]
    n = [int((y >= 0).sum()) for _, y in flat]
    expected = sum(bce(model(x), y, 1.0) * k for (x, y), k in zip(flat, n)) / sum(n)
    torch.testing.assert_close(mixed, expected)  # the mean over all labelled pixels
    card = trainer("lmnet")(cfg)
    assert card["finished"] and card["steps"] == 4 and card["input"]["H"] == 64
    assert card["randomisation"]["geometry"]["vlp16"]["H"] == 16
    with pytest.raises(ValueError, match="exclude each other"):
        DomainInputs(config("tiny", tmp_path, fmt="synthetic", val=("08",), sensors="vlp16"), options(TINY),
                     Randomisation.of({"sensors": "vlp16"}))


def _identity():
    from mos4d_bench.baselines.range_image.residuals import Normalisation

    return Normalisation(np.zeros(5, np.float32), np.ones(5, np.float32))
