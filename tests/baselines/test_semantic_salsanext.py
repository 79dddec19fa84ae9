"""``semantic-movable:weights=FOLDER``: a SalsaNext semantic release folder (random init, written here) loads, steps."""

import numpy as np
import pytest
import torch
import yaml

from mos4d_bench.baselines.range_image.salsanext import SalsaNext
from mos4d_bench.checks import check_method
from mos4d_bench.datasets import open_sequence
from mos4d_bench.method import make_method
from mos4d_bench.runner import run
from mos4d_bench.testing import write_toy_sequence
from mos4d_bench.weights import WeightsError

# semantic-kitti.yaml's learning_map_inv: 20 classes -> raw ids
LEARNING_MAP_INV = {0: 0, 1: 10, 2: 11, 3: 15, 4: 18, 5: 20, 6: 30, 7: 31, 8: 32, 9: 40, 10: 44, 11: 48, 12: 49,
                    13: 50, 14: 51, 15: 70, 16: 71, 17: 72, 18: 80, 19: 81}
ARCH = """
dataset:
  sensor:
    name: "HDL64"
    type: "spherical"
    fov_up: 3
    fov_down: -25
    img_prop:
      width: 128
      height: 16
    img_means: [12.12, 10.88, 0.23, -1.04, 0.21]
    img_stds: [12.32, 11.47, 6.91, 0.86, 0.16]
post:
  KNN:
    use: {knn}
    params:
      knn: 5
      search: 5
      sigma: 1.0
      cutoff: 1.0
"""


def write_release(folder, favour=None, knn=True, seed=0):
    """The release layout: a DataParallel state dict in SalsaNext_valid_best beside arch_cfg.yaml and data_cfg.yaml."""
    torch.manual_seed(seed)
    net = SalsaNext(nclasses=20, in_channels=5)
    if favour is not None:  # one class wins every pixel: the labels say which ids come out
        with torch.no_grad():
            net.logits.weight.zero_()
            net.logits.bias.fill_(-10.0)
            net.logits.bias[favour] = 10.0
    folder.mkdir(parents=True)
    state = {f"module.{k}": v for k, v in net.state_dict().items()}
    torch.save({"epoch": 3, "state_dict": state, "info": {"valid_acc": 0.5}}, folder / "SalsaNext_valid_best")
    (folder / "arch_cfg.yaml").write_text(ARCH.format(knn=str(knn).lower()))
    (folder / "data_cfg.yaml").write_text("learning_map_inv:\n" + "".join(f"  {k}: {v}\n" for k, v in
                                                                            LEARNING_MAP_INV.items()))
    return folder


@pytest.fixture(scope="module")
def toy(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("salsanext")
    return tmp, write_toy_sequence(tmp / "data", "00", n_scans=3, n_points=400)


def test_random_release_loads_steps_and_passes_check_method(toy, one_thread):
    tmp, root = toy
    folder = write_release(tmp / "random")
    method = make_method(f"semantic-movable:weights={folder}")
    assert not method.imported and method.timed
    params = method.params()
    assert params["H"] == 16 and params["W"] == 128 and params["knn"] is True and params["weights_sha256"]
    assert method.param_sources()["H"] == "weights" and method.param_sources()["k"] == "weights"
    report = check_method(f"semantic-movable:weights={folder}", n_scans=3, n_points=300)
    assert report["ok"]
    summary = run(f"semantic-movable:weights={folder}", open_sequence(root, "00"))
    assert summary["latency_ms_p50"] > 0 and summary["method"]["imported"] is False


@pytest.mark.parametrize("knn", [True, False])
def test_the_release_classes_map_to_raw_ids_and_movable_ones_to_moving(toy, one_thread, knn):
    tmp, root = toy
    seq = open_sequence(root, "00")
    car = make_method(f"semantic-movable:weights={write_release(tmp / f'car-{knn}', favour=1, knn=knn)}")
    road = make_method(f"semantic-movable:weights={write_release(tmp / f'road-{knn}', favour=9, knn=knn)}")
    obs = {"points": seq[0].points4(), "scan_index": np.int64(0)}
    for method, raw, moving in ((car, 10, 1.0), (road, 40, 0.0)):
        from mos4d_bench.env import ReplayEnv

        method.reset(ReplayEnv(sequence=seq).sequence_info)
        assert set(method.semantic(obs).tolist()) == {raw}
        assert set(method.step(obs).scores.tolist()) == {moving}


def test_bad_release_folders_name_the_file(toy):
    tmp, _ = toy
    folder = write_release(tmp / "bad")
    state = torch.load(folder / "SalsaNext_valid_best", weights_only=True)
    state["state_dict"]["module.logits.weight"] = torch.zeros(3, 32, 1, 1)  # the MOS release's 3 classes
    torch.save(state, folder / "SalsaNext_valid_best")
    shape = r"SalsaNext_valid_best: network key 'logits.weight' has shape \(3, 32, 1, 1\)"
    with pytest.raises(WeightsError, match=shape):
        make_method(f"semantic-movable:weights={folder}")
    with pytest.raises(WeightsError, match="not found"):
        make_method(f"semantic-movable:weights={tmp / 'nope'}")
    (folder / "data_cfg.yaml").unlink()
    with pytest.raises(WeightsError, match="data_cfg.yaml not found"):
        make_method(f"semantic-movable:weights={folder}")
    with pytest.raises(WeightsError, match="H=64 contradicts"):
        make_method(f"semantic-movable:weights={write_release(tmp / 'geo')},H=64")
    odd = write_release(tmp / "odd")
    arch = yaml.safe_load((odd / "arch_cfg.yaml").read_text())
    arch["arch"] = {"name": "DarkNet53"}
    (odd / "arch_cfg.yaml").write_text(yaml.safe_dump(arch))
    with pytest.raises(WeightsError, match=r"arch_cfg.yaml: arch.name 'DarkNet53' is neither SalsaNext nor RangeNet"):
        make_method(f"semantic-movable:weights={odd}")
