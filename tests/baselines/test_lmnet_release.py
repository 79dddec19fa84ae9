"""lmnet with the LiDAR-MOS release: SalsaNext, release model folders, the release's projection,
residual images and kNN."""

from __future__ import annotations

import doctest
import importlib
import json

import numpy as np
import pytest
import torch
import yaml
from typer.testing import CliRunner

from mos4d_bench.baselines.lmnet.method import LMNetMethod
from mos4d_bench.baselines.lmnet.release import read_release
from mos4d_bench.baselines.range_image.postprocess import rangenet_knn_votes, release_moving_scores
from mos4d_bench.baselines.range_image.projection import RangeProjection
from mos4d_bench.baselines.range_image.residuals import ResidualHistory
from mos4d_bench.baselines.range_image.salsanext import MOS_PARAMETERS, SalsaNext
from mos4d_bench.cli import app
from mos4d_bench.provenance import file_sha256
from mos4d_bench.testing import write_toy_sequence
from mos4d_bench.weights import WeightsError

pytestmark = pytest.mark.usefixtures("one_thread")
cli = CliRunner()
MEANS, STDS = [12.12, 10.88, 0.23, -1.04, 0.21], [12.32, 11.47, 6.91, 0.86, 0.16]  # the release's arch_cfg


@pytest.fixture(scope="module")
def reference(minkowski_reference):
    data = minkowski_reference("salsanext_lmnet_reference.npz")
    state = {k[len("state_dict/"):]: torch.from_numpy(np.asarray(data[k]))
             for k in data.files if k.startswith("state_dict/")}
    return {"state_dict": state, "input": data["input"].astype(np.float32), "probs": data["probs"],
            "n_parameters": int(data["n_parameters"])}


def random_release_state(n_input_scans=8, nclasses=3):
    torch.manual_seed(0)
    net = SalsaNext(nclasses, 5 + n_input_scans)
    return {"module." + k: v for k, v in net.state_dict().items()}


def release_folder(folder, state_dict, H=32, W=128, n_input_scans=8, fov=(20.0, -45.0), knn=True, data_cfg=True):
    """A model folder as LiDAR-MOS' train.py leaves it, written with PyYAML and torch.save."""
    folder.mkdir(parents=True, exist_ok=True)
    sensor = {"name": "HDL64", "type": "spherical", "fov_up": fov[0], "fov_down": fov[1],
              "img_prop": {"width": W, "height": H}, "img_means": MEANS, "img_stds": STDS,
              "n_input_scans": n_input_scans, "residual": True, "transform": False}
    knn_params = {"knn": 5, "search": 5, "sigma": 1.0, "cutoff": 1.0}
    arch = {"train": {"loss": "xentropy", "max_epochs": 150, "lr": 0.01, "residual": True,
                      "n_input_scans": n_input_scans},
            "post": {"CRF": {"use": False}, "KNN": {"use": knn, "params": knn_params}},
            "dataset": {"labels": "kitti", "scans": "kitti", "max_points": 150000, "sensor": sensor}}
    (folder / "arch_cfg.yaml").write_text(yaml.safe_dump(arch))
    if data_cfg:
        data = {"name": "kitti", "labels": {0: "unlabeled", 9: "static", 251: "moving"},
                "learning_map": {0: 0, 1: 0, 9: 1, 10: 1, 40: 1, 50: 1, 251: 2, 252: 2},
                "learning_map_inv": {0: 0, 1: 9, 2: 251}, "learning_ignore": {0: True, 1: False, 2: False}}
        (folder / "data_cfg.yaml").write_text(yaml.safe_dump(data))
    # 'info' holds NumPy scalars, which weights_only loading refuses: the restricted reader takes over.
    torch.save({"epoch": 149, "state_dict": state_dict, "optimizer": {"state": {}, "param_groups": []},
                "info": {"best_val_iou": np.float64(0.62), "valid_classes": np.array([0.0, 0.99, 0.62])},
                "scheduler": {"last_epoch": 149}}, folder / "SalsaNext_valid_best")
    return folder


def test_salsanext_layout_and_the_semantic_variant():
    net = SalsaNext(nclasses=3, in_channels=13)
    assert sum(p.numel() for p in net.parameters()) == MOS_PARAMETERS == 6_711_267
    state = net.state_dict()
    assert len(state) == 312 and list(state)[:2] == ["downCntx.conv1.weight", "downCntx.conv1.bias"]
    assert tuple(state["logits.weight"].shape) == (3, 32, 1, 1)
    semantic = SalsaNext(nclasses=20, in_channels=5).eval()  # the SalsaNext / RangeNet++ semantic release
    assert tuple(semantic.state_dict()["downCntx.conv1.weight"].shape) == (32, 5, 1, 1)
    with torch.no_grad():
        probs = semantic(torch.randn(1, 5, 16, 64))
    assert probs.shape == (1, 20, 16, 64) and torch.allclose(probs.sum(1), torch.ones(1, 16, 64))


def test_release_network_reproduces_its_reference_output(reference, tmp_path):
    assert reference["n_parameters"] == MOS_PARAMETERS
    folder = release_folder(tmp_path / "model", reference["state_dict"], H=64, W=512, fov=(3.0, -25.0))
    weights = read_release(folder)  # the 'module.' keys of the release, float16 tensors used as float32
    net = weights.model().eval()
    with torch.no_grad():
        probs = net(torch.from_numpy(reference["input"]))
    np.testing.assert_allclose(probs.numpy(), reference["probs"], atol=1e-5, rtol=0)
    # The method's pixel scores are > 0.5 exactly where the release's argmax says moving.
    method = LMNetMethod(weights=str(folder))
    score, labels = method._pixel_outputs(reference["input"][0])
    argmax = reference["probs"][0].argmax(0)
    np.testing.assert_array_equal(labels, argmax)
    np.testing.assert_array_equal(score > 0.5, argmax == 2)


def test_release_folder_runs_through_the_cli(tmp_path):
    folder = release_folder(tmp_path / "model_salsanext_residual_8", random_release_state())
    root = write_toy_sequence(tmp_path / "data", n_scans=4, n_points=1500)
    out = tmp_path / "out"
    res = cli.invoke(app, ["run", "--method", f"lmnet:weights={folder}", "--data", str(root), "--sequence", "00",
                           "--out", str(out)])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    params, sources = summary["method"]["params"], summary["method"]["param_sources"]
    geometry = (params["H"], params["W"], params["fov_up"], params["fov_down"], params["n_residuals"])
    assert geometry == (32, 128, 20.0, -45.0, 8)
    assert (params["variant"], params["weights_format"], params["convention"], params["vote"]) == \
        ("salsanext", "lidar-mos-salsanext", "lmnet", "hard")
    assert params["mean"] == MEANS and params["std"] == STDS and params["knn"] and params["k"] == 5
    assert params["weights_sha256"] == file_sha256(folder / "SalsaNext_valid_best")
    assert all(sources[k] == "weights" for k in ("H", "W", "fov_up", "fov_down", "n_residuals", "mean", "k", "vote"))
    assert (params["min_range"], params["max_range"]) == (2.0, 50.0) and sources["min_range"] == "default"
    assert summary["n_scans"] == 4 and 0.0 <= summary["iou_final"] <= 1.0


def test_release_folder_settings_bind_and_bad_folders_fail_in_one_line(tmp_path):
    folder = release_folder(tmp_path / "m", random_release_state())
    with pytest.raises(WeightsError, match=r"W=256 contradicts .*W=128"):
        LMNetMethod(weights=str(folder), W=256)
    assert LMNetMethod(weights=str(folder), W=256, strict=False).geometry["W"] == 256
    with pytest.raises(WeightsError, match="takes 8 residual images"):
        LMNetMethod(weights=str(folder), n_residuals=1, strict=False)
    root = write_toy_sequence(tmp_path / "data", n_scans=2, n_points=200)
    bad = {release_folder(tmp_path / "no_data_cfg", random_release_state(), data_cfg=False): "data_cfg.yaml not found",
           release_folder(tmp_path / "n1", random_release_state(), n_input_scans=1):
               "'downCntx.conv1.weight' has shape (32, 13, 1, 1), the network needs (32, 6, 1, 1)",
           tmp_path / "data": "not a LiDAR-MOS model folder"}
    for path, message in bad.items():
        res = cli.invoke(app, ["run", "-m", f"lmnet:weights={path}", "-d", str(root), "-o", str(tmp_path / "o")])
        assert res.exit_code == 2 and message in res.output and "Traceback" not in res.output, res.output


def _knn_by_loops(rng, labels, py, px, depth, nclasses, k, search, sigma, cutoff):
    """RangeNet++'s kNN written out point by point (an independent check of the vectorised one)."""
    H, W = rng.shape
    pad = search // 2
    padded_r = np.zeros((H + 2 * pad, W + 2 * pad), np.float32)
    padded_r[pad:pad + H, pad:pad + W] = rng
    padded_l = np.zeros((H + 2 * pad, W + 2 * pad), np.int64)
    padded_l[pad:pad + H, pad:pad + W] = labels
    ax = np.arange(search) - (search - 1) / 2
    g = np.exp(-(ax[None] ** 2 + ax[:, None] ** 2) / (2 * sigma**2))
    weight = 1 - g / g.sum()
    votes = np.zeros((len(py), nclasses), np.int64)
    for i, (y, x, d) in enumerate(zip(py, px, depth)):
        window = padded_r[y:y + search, x:x + search].copy()
        window[window < 0] = np.inf
        window[pad, pad] = d
        dist = (np.abs(window - d) * weight).ravel()
        for j in np.argsort(dist, kind="stable")[:k]:
            if dist[j] <= cutoff:
                votes[i, padded_l[y:y + search, x:x + search].ravel()[j]] += 1
    return votes


def test_release_knn_votes_match_a_point_by_point_version():
    gen = np.random.default_rng(0)
    H, W, M = 6, 20, 300
    rng = gen.uniform(2, 30, (H, W)).astype(np.float32)
    rng[gen.random((H, W)) < 0.2] = -1.0  # empty pixels
    labels = gen.integers(0, 3, (H, W))
    py, px = gen.integers(0, H, M), gen.integers(0, W, M)
    # Distinct ranges (no ties in the top-k), some points hidden behind their pixel's point.
    depth = (np.where(rng[py, px] > 0, rng[py, px], 10.0) + gen.uniform(0, 3, M)).astype(np.float32)
    depth[::7] = rng[py[::7], px[::7]].clip(min=1.0)
    got = rangenet_knn_votes(rng, labels, py, px, depth, 3, k=5, search=5, sigma=1.0, cutoff=1.0)
    np.testing.assert_array_equal(got, _knn_by_loops(rng, labels, py, px, depth, 3, 5, 5, 1.0, 1.0))
    scores = release_moving_scores(got, [2])
    release_label = np.where(got[:, 1:].max(1) > 0, got[:, 1:].argmax(1) + 1, 1)  # ties and no votes: static
    np.testing.assert_array_equal(scores > 0.5, release_label == 2)


def test_lmnet_convention_masks_point_zero_and_clips_residual_ranges():
    wall = np.array([[10.0, 0.0, 0.0], [0.0, 10.0, 0.0]], np.float32)
    near = np.array([[1.0, 0.0, 0.0]], np.float32)  # nearer than min_range, in the wall point's pixel
    current = np.vstack([wall, near])
    past = wall * np.float32(1.05)
    pose = np.eye(4)
    out = {}
    for convention in ("lmnet", "v1"):
        proj = RangeProjection(H=4, W=8, fov_up=10.0, fov_down=-10.0, convention=convention)
        history = ResidualHistory(proj, n_residuals=1, min_range=2.0, max_range=50.0)
        history.push(past, pose)
        image, residuals = history.push(current, pose)
        out[convention] = (image, residuals)
    lmnet_img, lmnet_res = out["lmnet"]
    v1_img, v1_res = out["v1"]
    front = lmnet_img.py[0], lmnet_img.px[0]
    side = lmnet_img.py[1], lmnet_img.px[1]
    # Point 2 (1 m) wins its pixel in the image, but LMNet's residual range images drop it first.
    assert lmnet_img.range[front] == pytest.approx(1.0) and v1_img.range[front] == pytest.approx(1.0)
    assert lmnet_res[0][front] == pytest.approx(0.05, rel=1e-5) and v1_res[0][front] == 0.0
    # The release feeds the pixel of point 0 as empty (its mask is index > 0); v1 does not.
    side_point0 = RangeProjection(H=4, W=8, fov_up=10.0, fov_down=-10.0, convention="lmnet").project(wall)
    pixel = side_point0.py[0], side_point0.px[0]
    assert not side_point0.mask[pixel] and side_point0.valid[pixel]
    assert lmnet_res[0][side] == pytest.approx(0.05, rel=1e-5) and v1_res[0][side] == pytest.approx(0.05, rel=1e-5)


@pytest.mark.parametrize("module", ["salsanext", "postprocess", "projection", "residuals", "network"])
def test_docstring_examples(module):
    result = doctest.testmod(importlib.import_module(f"mos4d_bench.baselines.range_image.{module}"))
    assert result.failed == 0 and result.attempted > 0
