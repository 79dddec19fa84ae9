"""lmnet: range projection, residual images, kNN back-projection, the network, and a brief training run."""

import numpy as np
import pytest
import torch

from mos4d_bench.baselines.lmnet.method import LMNetMethod
from mos4d_bench.baselines.range_image.network import RangeNet, parameter_count
from mos4d_bench.baselines.range_image.postprocess import knn_scores
from mos4d_bench.baselines.range_image.projection import RangeProjection
from mos4d_bench.baselines.range_image.residuals import ResidualHistory
from mos4d_bench.datasets import open_sequence
from mos4d_bench.method import SequenceInfo, make_method
from mos4d_bench.runner import run
from mos4d_bench.scoring.confusion import Confusion
from mos4d_bench.testing import write_toy_sequence
from mos4d_bench.training import TrainConfig, trainer

TINY = {"H": 16, "W": 128, "fov_up": 20.0, "fov_down": -45.0}


def test_projection_keeps_the_nearest_point_and_profiles():
    proj = RangeProjection(H=8, W=16, fov_up=10.0, fov_down=-10.0)
    points = np.array([[10.0, 0, 0, 0.2], [20.0, 0, 0, 0.9], [0, -5.0, 0, 0.5]], np.float32)
    image = proj.project(points)
    assert image.range.shape == (8, 16) and image.xyz.shape == (8, 16, 3)
    assert image.py[0] == image.py[1] and image.px[0] == image.px[1]  # same pixel
    assert image.range[image.py[0], image.px[0]] == 10.0 and image.index[image.py[0], image.px[0]] == 0
    assert image.remission[image.py[2], image.px[2]] == pytest.approx(0.5)
    assert image.valid.sum() == 2
    assert image.px[0] == 8  # straight ahead is the middle column
    hdl = RangeProjection.for_sensor("hdl64")
    assert (hdl.H, hdl.W, hdl.fov_up, hdl.fov_down) == (64, 2048, 3.0, -25.0)
    assert RangeProjection.for_sensor("vlp16", W=512).W == 512
    assert RangeProjection.for_sensor("hdl64", {"beams": 64, "azimuth": 1024}).W == 1024


def test_residuals_cancel_for_static_scenes_and_not_for_movers():
    rng = np.random.default_rng(0)
    proj = RangeProjection(H=16, W=64, fov_up=10.0, fov_down=-10.0)
    # A static ring of wall at 10 m and an object at 5 m that jumps between the scans.
    angles = rng.uniform(-np.pi, np.pi, 3000)
    wall = np.c_[10 * np.cos(angles), 10 * np.sin(angles), rng.uniform(-1, 1, 3000)]
    history = ResidualHistory(proj, n_residuals=2)
    pose0, pose1 = np.eye(4), np.eye(4)
    pose1[0, 3] = 1.0  # the sensor moves 1 m forward: static points shift by -1 m in its frame
    obj0 = np.array([[5.0, 0.0, 0.0]])
    _, res0 = history.push(np.vstack([wall, obj0]).astype(np.float32), pose0)
    assert not res0.any()  # no past scans yet
    obj1 = np.array([[0.0, 5.0, 0.0]])  # the object moved in the world
    current = np.vstack([wall - [1.0, 0, 0], obj1]).astype(np.float32)
    image, res1 = history.push(current, pose1)
    assert res1.shape == (2, 16, 64) and not res1[1].any()
    moved_px = image.py[-1], image.px[-1]
    assert res1[0][moved_px] > 0.5  # 5 m against the wall at ~10 m behind it
    assert np.median(res1[0][res1[0] > 0]) < 0.05  # the wall cancels out


def test_knn_gives_hidden_points_their_own_label():
    rng_img = np.full((5, 5), 20.0, np.float32)
    rng_img[2, 2] = 5.0
    prob = np.zeros((5, 5), np.float32)
    prob[2, 2] = 1.0
    py, px = np.array([2, 2, 0]), np.array([2, 2, 0])
    scores = knn_scores(rng_img, prob, py, px, np.array([5.0, 20.0, 20.0], np.float32))
    assert scores[0] == 1.0 and scores[1] < 0.5 and scores[2] == 0.0


def test_network_shapes_and_parameter_count():
    net = RangeNet(in_channels=13)
    assert net(torch.zeros(1, 13, 16, 100)).shape == (1, 1, 16, 100)  # odd widths are padded and cropped
    assert 1e5 < parameter_count(net) < 1e6  # SalsaNext has 6.7 M


def test_missing_weights_name_the_train_command(tmp_path):
    # Settings come from the weights, so a missing file is found when the method is built.
    with pytest.raises(FileNotFoundError, match="mos4d-bench train lmnet"):
        make_method(f"lmnet:weights={tmp_path / 'none.pt'}")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """lmnet briefly trained on tiny range images of a moving box (and a parked one, so that
    position alone cannot tell)."""
    root = tmp_path_factory.mktemp("lmnet")
    write_toy_sequence(root, "00", n_scans=10, n_points=3000, seed=0, box_speed=15.0)
    write_toy_sequence(root, "01", n_scans=10, n_points=3000, seed=1, box_speed=0.0)
    write_toy_sequence(root, "02", n_scans=10, n_points=3000, seed=2, box_speed=15.0)
    params = {**TINY, "n_residuals": 2, "widths": "8-8-16", "crop": 64, "lr": 1e-2, "pos_weight": 3.0,
              "val_stride": 1, "point_eval": False}
    config = TrainConfig("lmnet", root, ["00", "01"], ["02"], root / "run", seed=0, epochs=12, params=params)
    card = trainer("lmnet")(config)
    return root, torch.load(root / "run" / "best.pt", weights_only=True), card


def test_briefly_trained_lmnet_finds_the_moving_box(trained):
    root, bundle, card = trained
    assert card["val_iou_pixels"] > 0.5
    assert bundle["config"]["convention"] == "lmnet" and card["input"]["convention"] == "lmnet"
    assert (root / "run" / "curves.csv").is_file() and (root / "run" / "curves.png").is_file()
    assert "mos4d-bench train lmnet" in (root / "run" / "best.md").read_text()
    seq = open_sequence(root, "02")
    method = LMNetMethod.from_bundle(bundle, **TINY)
    method.reset(SequenceInfo("02", len(seq), seq.scan_period, True))
    counts, box_scores, other_scores = Confusion(), [], []
    for scan in seq:
        scores = method.step({"points": scan.points4(), "pose": scan.pose, "timestamp": scan.timestamp,
                              "scan_index": scan.index}).scores
        assert scores.shape == (len(scan),) and np.all((scores >= 0) & (scores <= 1))
        if scan.index > 0:  # the first scan has no residuals
            counts.add(Confusion.of(scores > 0.5, scan.labels))
            box_scores.append(scores[scan.labels == 1])
            other_scores.append(scores[scan.labels == 0])
    assert counts.iou > 0.3
    assert np.mean(np.concatenate(box_scores)) > 0.5 > np.mean(np.concatenate(other_scores))


def test_trained_lmnet_is_deterministic_through_the_harness(trained):
    root, bundle, _ = trained
    seq = open_sequence(root, "02")
    first = run(LMNetMethod.from_bundle(bundle, **TINY), seq)
    second = run(LMNetMethod.from_bundle(bundle, **TINY), seq)
    assert first["iou_final"] == second["iou_final"] and (first["tp"], first["fp"]) == (second["tp"], second["fp"])
    assert first["method"]["params"]["n_residuals"] == 2
