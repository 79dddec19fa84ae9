"""mos4d weights: the 4DMOS release's Lightning checkpoints, the project's own files and the
settings they carry, and one-line errors for files that are not 4DMOS weights."""

from __future__ import annotations

import json
import pickle
import sys
import types

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.datasets.writer import SequenceWriter
from mos4d_bench.methods.mos4d.method import DEFAULT_WEIGHTS, Mos4dMethod
from mos4d_bench.methods.mos4d.network import MinkUNet14, forward_points
from mos4d_bench.methods.mos4d.settings import read_weights, settings_from_hparams
from mos4d_bench.provenance import file_sha256
from mos4d_bench.weights import WeightsError

pytestmark = pytest.mark.usefixtures("one_thread")
cli = CliRunner()
LIGHTNING = "pytorch_lightning.utilities.parsing"


@pytest.fixture(scope="module")
def ref(minkowski_reference):
    data = minkowski_reference("minkunet14_reference.npz")
    state = {k[len("state_dict/"):]: torch.from_numpy(np.asarray(data[k]))
             for k in data.files if k.startswith("state_dict/")}
    return {"state_dict": state, "points": data["points_xyzt"], "logits": data["logits"],
            "voxel": float(data["voxel_size"])}


class AttributeDict(dict):
    """Lightning's AttributeDict (a dict whose items are also attributes), pickled under Lightning's name."""

    def __getattr__(self, key):
        return self[key]

    def __setattr__(self, key, value):
        self[key] = value


class ModelCheckpoint:
    """A stand-in for a Lightning callback object whose state a checkpoint pickles."""

    def __init__(self):
        self.monitor, self.best_model_score = "val_moving_iou_step0", torch.tensor(0.7)


class Trap:
    """Unpickling this would call ``print``: the reader must not."""

    def __reduce__(self):
        return (print, ("code from the checkpoint ran",))


def lightning_checkpoint(path, state_dict, n_past_steps=3, dt=0.2, voxel=0.1, transform=True, monkeypatch=None):
    """Save a checkpoint laid out as the 4DMOS release's, with classes pickled under Lightning's
    module names; afterwards those modules are gone again, so the classes cannot be imported."""
    fake = types.ModuleType(LIGHTNING)
    for cls in (AttributeDict, ModelCheckpoint):
        cls.__module__ = LIGHTNING
        setattr(fake, cls.__name__, cls)
    hparams = AttributeDict(EXPERIMENT={"ID": "test"}, DATA={"TRANSFORM": transform, "POSES": "poses.txt",
                                                               "VOXEL_SIZE": voxel, "DELTA_T_DATA": 0.1},
                            MODEL={"DELTA_T_PREDICTION": dt, "N_PAST_STEPS": n_past_steps}, TRAIN={"LR": 1e-4})
    ckpt = {"epoch": 59, "global_step": 1000, "pytorch-lightning_version": "1.6.4",
            "state_dict": {**{"model.MinkUNet." + k: v for k, v in state_dict.items()},
                           "MOSLoss.loss.weight": torch.tensor([0.0, 0.5, 0.5])},
            "callbacks": {"ModelCheckpoint": ModelCheckpoint()},
            "optimizer_states": [{"state": {}, "param_groups": []}],
            "hyper_parameters": hparams, "trap": Trap()}
    with monkeypatch.context() as m:
        for name in ("pytorch_lightning", "pytorch_lightning.utilities", LIGHTNING):
            m.setitem(sys.modules, name, fake)
        torch.save(ckpt, path)
    for cls in (AttributeDict, ModelCheckpoint):
        cls.__module__ = __name__
    assert "pytorch_lightning" not in sys.modules
    with pytest.raises((pickle.UnpicklingError, ModuleNotFoundError, AttributeError)):
        torch.load(path, weights_only=True)  # what a plain weights-only load makes of it
    return path


def reference_sequence(root, points):
    """The reference's three scans (t = 0, 1, 2) at frames 0, 2 and 4 of a 0.1 s sequence; frames
    1 and 3 hold other points. A window of N = 3 scans 0.2 s apart ending at frame 4 is the reference."""
    scans = [points[points[:, 3] == t, :3] for t in range(3)]
    with SequenceWriter(root, "00", tr=np.eye(4)) as writer:
        for frame in range(5):
            xyz = scans[frame // 2] if frame % 2 == 0 else scans[0][::3] + np.float32(0.05)
            writer.add(np.ascontiguousarray(xyz, np.float32), np.eye(4), 0.1 * frame,
                       semantic=np.full(len(xyz), 40, np.uint16))
    return root


def test_release_checkpoint_runs_through_the_cli_with_the_reference_logits(ref, tmp_path, monkeypatch):
    ckpt = lightning_checkpoint(tmp_path / "5_scans.ckpt", ref["state_dict"], monkeypatch=monkeypatch)
    root = reference_sequence(tmp_path / "data", ref["points"])
    cache, out = tmp_path / "cache", tmp_path / "out"
    res = cli.invoke(app, ["run", "--method", f"mos4d:weights={ckpt},max_range=100,cache={cache}", "--data", str(root),
                           "--sequence", "00", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "code from the checkpoint ran" not in res.output and "pytorch_lightning" not in sys.modules
    summary = json.loads((out / "summary.json").read_text())
    params, sources = summary["method"]["params"], summary["method"]["param_sources"]
    assert (params["n_scans"], params["dt"], params["voxel_size"]) == (3, 0.2, pytest.approx(ref["voxel"]))
    assert all(sources[k] == "weights" for k in ("n_scans", "dt", "voxel_size", "poses"))
    assert sources["prior"] == "default" and params["prior"] == 0.25  # the release stores no prior: the paper's
    assert params["weights_format"] == "4dmos-lightning" and params["weights_sha256"] == file_sha256(ckpt)
    assert summary["method"]["horizon"] == 4  # (N - 1) * dt / scan period
    # The window of frame 4 (frames 0, 2, 4 in that order) is the reference's 4D cloud.
    (logits,) = cache.rglob("000004.npy")
    want = np.concatenate([ref["logits"][ref["points"][:, 3] == t] for t in range(3)])
    np.testing.assert_allclose(np.load(logits), want[:, 2] - want[:, 1], atol=1e-5, rtol=0)


def test_release_checkpoint_network_gives_the_reference_logits(ref, tmp_path, monkeypatch):
    weights = read_weights(lightning_checkpoint(tmp_path / "w.ckpt", ref["state_dict"], monkeypatch=monkeypatch))
    assert weights.format == "4dmos-lightning"
    assert f"{LIGHTNING}.AttributeDict" in weights.foreign and "builtins.print" in weights.foreign
    with torch.no_grad():
        logits = forward_points(weights.model(), torch.from_numpy(ref["points"]), weights.settings["voxel_size"])
    np.testing.assert_allclose(logits.numpy(), ref["logits"], atol=1e-5, rtol=0)


def _random_state():
    torch.manual_seed(0)
    return MinkUNet14().state_dict()


def test_user_values_that_contradict_the_checkpoint_fail_unless_not_strict(tmp_path, monkeypatch):
    ckpt = lightning_checkpoint(tmp_path / "10_scans.ckpt", _random_state(), n_past_steps=10, dt=0.1,
                                transform=False, monkeypatch=monkeypatch)
    method = Mos4dMethod(weights=str(ckpt))
    assert (method.n_scans, method.dt, method.voxel_size, method.poses) == (10, 0.1, 0.1, False)  # [D]: no poses
    with pytest.raises(WeightsError, match=r"n_scans=5 contradicts .*10_scans.ckpt.*n_scans=10"):
        Mos4dMethod(weights=str(ckpt), n_scans=5)
    relaxed = Mos4dMethod(weights=str(ckpt), n_scans=5, strict=False)
    assert relaxed.n_scans == 5 and relaxed.param_sources()["n_scans"] == "user"
    assert Mos4dMethod(weights=str(ckpt), prior=0.4, poses=True).poses  # defaults, not trained settings: free


def test_cli_refuses_bad_weights_in_one_line(tmp_path):
    root = tmp_path / "data"
    from mos4d_bench.testing import write_toy_sequence

    write_toy_sequence(root, n_scans=2, n_points=100)
    text = tmp_path / "notes.ckpt"
    text.write_text("not a checkpoint\n")
    state = _random_state()
    missing = tmp_path / "missing.pt"
    torch.save({k: v for k, v in state.items() if not k.startswith("block3")}, missing)
    shaped = tmp_path / "shaped.pt"
    torch.save({**state, "final.kernel": torch.zeros(8, 20)}, shaped)
    cases = {text: "not a PyTorch checkpoint", missing: "'block3.0.conv1.kernel' is missing",
             shaped: "'final.kernel' has shape (8, 20)", tmp_path / "none.ckpt": "not found"}
    for path, message in cases.items():
        res = cli.invoke(app, ["run", "-m", f"mos4d:weights={path}", "-d", str(root), "-o", str(tmp_path / "o")])
        assert res.exit_code == 2, res.output
        assert message in res.output and str(path.name) in res.output, res.output
        assert "Traceback" not in res.output and len(res.output.strip().splitlines()) <= 2, res.output


def test_bare_state_dict_gets_the_papers_settings(tmp_path):
    path = tmp_path / "minkunet.pt"
    torch.save({"module.MinkUNet." + k: v for k, v in _random_state().items()}, path)
    method = Mos4dMethod(weights=str(path))
    assert method.params()["weights_format"] == "minkunet-state-dict"
    assert (method.n_scans, method.dt, method.voxel_size, method.prior, method.max_range) == (10, 0.1, 0.1, 0.25, 50.0)
    assert set(method.param_sources().values()) <= {"default", "user", "weights"}


def test_shipped_weights_carry_their_validated_settings():
    method = Mos4dMethod()
    params, sources = method.params(), method.param_sources()
    keys = ("n_scans", "dt", "voxel_size", "max_range", "prior")
    assert all(sources[k] == "weights" for k in keys)
    card = json.loads((DEFAULT_WEIGHTS.parent / "model_card.json").read_text())
    # the trainer wrote the settings it trained and validated with into the file and its card
    assert read_weights(DEFAULT_WEIGHTS).settings == card["settings"]
    assert {k: params[k] for k in keys} == {k: card["settings"][k] for k in keys}
    by_prior = card["prior_selection"]["final_iou_by_prior"]
    assert float(max(by_prior, key=by_prior.get)) == params["prior"]  # p0 chosen on validation
    assert card["shipped"]["sha256"] == file_sha256(DEFAULT_WEIGHTS)  # the card describes the shipped bytes
    assert DEFAULT_WEIGHTS.name == "mos4d_urban_dr.pt"  # Table I's model: a plain `mos4d` is its row
    assert card["command"] in {s["command"] for s in card["sittings"]}  # the card quotes a sitting that ran


def test_describe_shows_values_and_sources():
    res = cli.invoke(app, ["describe", "mos4d:prior=0.3", "--json"])
    assert res.exit_code == 0, res.output
    rows = {r["name"]: r for r in json.loads(res.stdout)["settings"]}
    assert rows["prior"]["value"] == 0.3 and rows["prior"]["source"] == "user"
    assert rows["n_scans"]["value"] == 5 and rows["n_scans"]["source"] == "weights"
    assert rows["min_range"]["source"] == "default"
    bad = cli.invoke(app, ["describe", "mos4d:voxel_size=0.1"])
    assert bad.exit_code == 2 and "voxel_size=0.1 contradicts" in bad.output


class MOSConfig:
    """A pydantic-like config object of 4DMOS after its 2024 rewrite (pickled with its __dict__)."""

    def __init__(self):
        self.voxel_size_mos, self.delay_mos, self.prior = 0.1, 10, 0.25
        self.max_range_mos, self.min_range_mos = 50.0, 0.0


def test_hyperparameters_of_4dmos_after_its_rewrite(tmp_path, monkeypatch):
    fake = types.ModuleType("mos4d.config.config")
    MOSConfig.__module__ = "mos4d.config.config"
    fake.MOSConfig = MOSConfig
    with monkeypatch.context() as m:
        for name in ("mos4d", "mos4d.config", "mos4d.config.config"):
            m.setitem(sys.modules, name, fake)
        torch.save({"state_dict": {"mos.MinkUNet." + k: v for k, v in _random_state().items()},
                    "hyper_parameters": {"mos": MOSConfig(), "data": {"max_range": 100.0}}}, tmp_path / "new.ckpt")
    MOSConfig.__module__ = __name__
    weights = read_weights(tmp_path / "new.ckpt")
    assert weights.format == "4dmos-lightning"
    assert weights.settings == {"voxel_size": 0.1, "n_scans": 10, "prior": 0.25, "max_range": 50.0, "min_range": 0.0}
    both = {"DATA": {"VOXEL_SIZE": 0.1}, "MODEL": {"VOXEL_SIZE": 0.2, "N_PAST_STEPS": 5, "DELTA_T_PREDICTION": 0.1}}
    assert settings_from_hparams(both)["voxel_size"] == 0.1  # DATA.VOXEL_SIZE first, as 4DMOS reads it
    assert settings_from_hparams({"hparams": {"MODEL": {"VOXEL_SIZE": 0.2}}})["voxel_size"] == 0.2
