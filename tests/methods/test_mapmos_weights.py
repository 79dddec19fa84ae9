"""MapMOS weights: the release's Lightning checkpoint (config objects of the uninstalled ``mapmos`` package)
read safely with its settings, one-line errors for broken files, and the one-channel network against
MinkowskiEngine's reference logits."""

from __future__ import annotations

import json
import pickle
import sys
import textwrap

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.methods.mapmos.method import MapMOSMethod
from mos4d_bench.methods.mapmos.network import build_network, forward_points
from mos4d_bench.methods.mapmos.settings import read_weights
from mos4d_bench.testing import write_toy_sequence
from mos4d_bench.weights import WeightsError

pytestmark = pytest.mark.usefixtures("one_thread")
cli = CliRunner()

# A stand-in for MapMOS' config module (pydantic models pickle their fields under ``__dict__``) and for
# Lightning's AttributeDict, importable only while the checkpoint is written.
RELEASE_MODULES = {
    "mapmos/__init__.py": "",
    "mapmos/config/__init__.py": "",
    "mapmos/config/config.py": '''
        class _Model:
            def __init__(self, **fields):
                self.__dict__.update(fields)

            def __getstate__(self):  # pydantic v2's layout
                return {"__dict__": dict(self.__dict__), "__pydantic_extra__": None,
                        "__pydantic_fields_set__": set(self.__dict__), "__pydantic_private__": None}

        class DataConfig(_Model): pass
        class OdometryConfig(_Model): pass
        class MOSConfig(_Model): pass
        class TrainingConfig(_Model): pass
    ''',
    "pytorch_lightning/__init__.py": "",
    "pytorch_lightning/utilities/__init__.py": "",
    "pytorch_lightning/utilities/parsing.py": "class AttributeDict(dict):\n    pass\n",
}


def release_checkpoint(path, state_dict, folder, mos=None):
    """Write ``path`` as MapMOS' TrainingModule checkpoints are laid out, then make the classes unimportable."""
    for name, text in RELEASE_MODULES.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_text(textwrap.dedent(text))
    sys.path.insert(0, str(folder))
    try:
        from mapmos.config.config import DataConfig, MOSConfig, OdometryConfig, TrainingConfig
        from pytorch_lightning.utilities.parsing import AttributeDict

        mos_fields = {"voxel_size_mos": 0.1, "delay_mos": 10, "max_range_mos": 50.0, "min_range_mos": 0.0,
                      "voxel_size_belief": 0.25, "max_range_belief": 150, **(mos or {})}
        hparams = AttributeDict(out_dir="results", data=DataConfig(deskew=True, max_range=100.0, min_range=3.0),
                                odometry=OdometryConfig(voxel_size=0.5, max_points_per_voxel=20, initial_threshold=2.0,
                                                        min_motion_th=0.1),
                                mos=MOSConfig(**mos_fields), training=TrainingConfig(id="mapmos", lr=1e-4))
        torch.save({"epoch": 99, "global_step": 123, "pytorch-lightning_version": "1.9.0",
                    "state_dict": {"mos.MinkUNet." + k: v for k, v in state_dict.items()},
                    "optimizer_states": [{"state": {}, "param_groups": []}], "lr_schedulers": [],
                    "hparams_name": "kwargs", "hyper_parameters": hparams}, path)
    finally:
        sys.path.remove(str(folder))
        for name in [m for m in sys.modules if m.split(".")[0] in ("mapmos", "pytorch_lightning")]:
            del sys.modules[name]
        for name in RELEASE_MODULES:
            (folder / name).unlink()
    with pytest.raises(ModuleNotFoundError):
        __import__("mapmos.config.config")
    with pytest.raises((pickle.UnpicklingError, ModuleNotFoundError, AttributeError)):
        torch.load(path, weights_only=True)  # a plain weights-only load refuses it
    return path


@pytest.fixture(scope="module")
def ref(minkowski_reference):
    data = minkowski_reference("minkunet14_reference.npz")
    state = {k[len("state_dict/"):]: torch.from_numpy(np.asarray(data[k]))
             for k in data.files if k.startswith("state_dict/")}
    return {"state_dict": state, "points": torch.from_numpy(data["points_xyzt"]), "logits": data["logits"],
            "voxel": float(data["voxel_size"])}


def one_channel(state, column):
    return {**state, "final.kernel": state["final.kernel"][:, column:column + 1].clone(),
            "final.bias": state["final.bias"][:, column:column + 1].clone()}


def random_state(seed=0):
    torch.manual_seed(seed)
    return build_network().state_dict()


def test_the_one_channel_network_reproduces_minkowski_engine(ref, conv_path):
    constant = torch.full((len(ref["points"]), 1), 0.5)  # the reference's input feature
    for column in range(3):
        net = build_network().eval()
        net.load_state_dict(one_channel(ref["state_dict"], column))
        with torch.no_grad():
            logits = forward_points(net, ref["points"], constant, ref["voxel"])[:, 0].numpy()
        np.testing.assert_allclose(logits, ref["logits"][:, column], atol=1e-4, rtol=0)


def test_the_release_checkpoint_gives_the_reference_logits(ref, tmp_path):
    path = release_checkpoint(tmp_path / "mapmos.ckpt", one_channel(ref["state_dict"], 2), tmp_path)
    weights = read_weights(path)
    assert weights.format == "mapmos-lightning" and weights.notes == {"deskew": True}
    assert "mapmos.config.config.MOSConfig" in weights.foreign
    with torch.no_grad():
        logits = forward_points(weights.model(), ref["points"], torch.full((len(ref["points"]), 1), 0.5), ref["voxel"])
    np.testing.assert_allclose(logits[:, 0].numpy(), ref["logits"][:, 2], atol=1e-4, rtol=0)


def test_the_release_checkpoint_carries_its_settings(tmp_path):
    mos = {"delay_mos": 5, "max_range_mos": -1.0, "voxel_size_belief": 0.5, "max_range_belief": 120}
    path = release_checkpoint(tmp_path / "mapmos.ckpt", random_state(), tmp_path, mos=mos)
    method = MapMOSMethod(weights=str(path))
    params, sources = method.params(), method.param_sources()
    assert (params["delay"], params["max_range"], params["belief_voxel_size"], params["belief_range"]) == (
        5, -1.0, 0.5, 120.0)
    assert (params["map_voxel_size"], params["map_points_per_voxel"], params["map_min_range"],
            params["map_max_range"], params["voxel_size"]) == (0.5, 20, 3.0, 100.0, 0.1)
    assert all(sources[k] == "weights" for k in ("delay", "max_range", "belief_range", "map_voxel_size",
                                                  "map_points_per_voxel", "voxel_size"))
    assert sources["map"] == "default" and params["weights_format"] == "mapmos-lightning" and method.horizon == 4
    with pytest.raises(WeightsError, match=r"voxel_size=0.2 contradicts .*mapmos.ckpt"):
        MapMOSMethod(weights=str(path), voxel_size=0.2)
    assert MapMOSMethod(weights=str(path), delay=1).horizon == 0  # inference settings stay free


def test_the_release_checkpoint_runs_through_the_cli(tmp_path):
    path = release_checkpoint(tmp_path / "mapmos.ckpt", random_state(), tmp_path)
    root = write_toy_sequence(tmp_path / "data", n_scans=4, n_points=300)
    res = cli.invoke(app, ["run", "-m", f"mapmos:weights={path},threads=1", "-d", str(root), "-o", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["method"]["params"]["weights_format"] == "mapmos-lightning" and summary["method"]["horizon"] == 9
    assert summary["n_scans"] == 4 and summary["iou_final"] is not None


def test_broken_weights_are_one_line(tmp_path):
    root = write_toy_sequence(tmp_path / "data", n_scans=2, n_points=100)
    text = tmp_path / "notes.ckpt"
    text.write_text("not a checkpoint\n")
    state = random_state()
    missing = tmp_path / "missing.ckpt"
    torch.save({"state_dict": {"mos.MinkUNet." + k: v for k, v in state.items() if not k.startswith("block3")}},
               missing)
    three = tmp_path / "mos4d.pt"
    torch.save({**state, "final.kernel": torch.zeros(8, 3), "final.bias": torch.zeros(1, 3)}, three)
    listed = tmp_path / "list.pt"
    torch.save([1, 2, 3], listed)
    cases = {text: "not a PyTorch checkpoint", missing: "'block3.0.conv1.kernel' is missing",
             three: "(a 4DMOS model has 3 outputs)", listed: "not MapMOS weights",
             tmp_path / "none.ckpt": "not found (shipped: "}
    for path, message in cases.items():
        res = cli.invoke(app, ["run", "-m", f"mapmos:weights={path}", "-d", str(root), "-o", str(tmp_path / "o")])
        assert res.exit_code == 2, res.output
        assert message in res.output and path.name in res.output, res.output
        assert "Traceback" not in res.output and len(res.output.strip().splitlines()) == 1, res.output
