"""``mos4d-bench train mapmos`` at tiny settings: it trains, resumes, writes its card and weights ``mapmos:weights=``
runs; its samples hold what the method would feed the network."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.datasets import open_sequence
from mos4d_bench.methods.mapmos import samples as S
from mos4d_bench.methods.mapmos.train import DEFAULTS
from mos4d_bench.testing import write_toy_sequence
from mos4d_bench.training import trainers

pytestmark = pytest.mark.usefixtures("one_thread")
cli = CliRunner()
TINY = ["--param", "planes=4-4-8-8-8-8-4-4", "--param", "init_dim=4", "--param", "samples_per_epoch=3",
        "--param", "val_stride=2", "--param", "eval_scans=4", "--param", "save_every=2"]


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("mapmos-train")
    write_toy_sequence(root, "00", n_scans=6, n_points=600, seed=0)
    write_toy_sequence(root, "08", n_scans=4, n_points=600, seed=3)
    return root


def test_samples_are_the_scan_and_the_map_of_earlier_scans_with_labels(root):
    seq = open_sequence(root, "00")
    samples = dict(S.replay(seq, DEFAULTS))
    assert sorted(samples) == list(range(len(seq)))
    assert len(samples[0]["map"]) == 0  # the first scan has no map yet
    for i, sample in samples.items():
        scan = seq[i]
        valid = scan.labels != -1
        near = np.linalg.norm(scan.points[valid], axis=1) <= 50.0
        assert np.allclose(sample["scan"], scan.points[valid][near])
        assert (sample["scan_labels"] == scan.labels[valid][near]).all()
        if i:
            assert set(sample["map_age"].tolist()) <= set(range(1, i + 1))
            assert 0 < sample["map_labels"].mean() < 0.5  # the box's map points are moving, the rest static
    xyzt, indices, labels = S.to_points(samples[3])
    assert set(np.unique(xyzt[:, 3])) == {0.0, -1.0} and indices.max() == 0 and indices.min() <= -1


def test_it_trains_resumes_and_its_weights_run(root, tmp_path):
    assert trainers()["mapmos"] == "mos4d_bench.methods.mapmos.train:train"
    out = tmp_path / "run"
    base = ["train", "mapmos", "--data", str(root), "--train", "00", "--val", "08", "--out", str(out)]
    res = cli.invoke(app, [*base, "--epochs", "1", *TINY])
    assert res.exit_code == 0, res.output
    first = json.loads((out / "best.json").read_text())
    assert first["finished"] and first["steps"] == 3 and first["settings"]["delay"] == 10
    res = cli.invoke(app, [*base, "--epochs", "2", "--resume", *TINY])
    assert res.exit_code == 0, res.output
    card = json.loads((out / "best.json").read_text())
    assert card["steps"] == 6 and card["epochs"] == 2 and len(card["sittings"]) == 2
    assert card["command"] in {s["command"] for s in card["sittings"]}
    assert set(card["harness_eval"]) >= {"iou_online", "iou_final"} and (out / "best.md").is_file()
    last = torch.load(out / "last.pt", weights_only=True)
    assert last["epoch"] == 2 and last["global_step"] == 6
    res = cli.invoke(app, ["run", "-m", f"mapmos:weights={out / 'best.pt'}", "-d", str(root), "-s", "08",
                           "-o", str(tmp_path / "o")])
    assert res.exit_code == 0, res.output
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["method"]["params"]["weights_format"] == "mos4d-bench"
    assert summary["method"]["param_sources"]["delay"] == "weights"


def test_unknown_parameters_are_refused(root, tmp_path):
    res = cli.invoke(app, ["train", "mapmos", "--data", str(root), "--train", "00", "--val", "08", "--out",
                           str(tmp_path / "x"), "--param", "n_scans=3"])
    assert res.exit_code == 2 and "unknown mapmos training parameter" in res.output


def test_init_starts_from_its_weights_and_refuses_other_widths(root, tmp_path):
    base = ["train", "mapmos", "--data", str(root), "--train", "00", "--val", "08", "--epochs", "1"]
    first = tmp_path / "first"
    assert cli.invoke(app, [*base, "--out", str(first), *TINY, "--param", "eval_scans=0"]).exit_code == 0
    start = torch.load(first / "best.pt", weights_only=True)["state_dict"]
    # lr 0: the fine-tuned network is its init's, tensor for tensor
    res = cli.invoke(app, [*base, "--out", str(tmp_path / "tuned"), *TINY, "--param", "eval_scans=0",
                           "--param", f"init={first / 'best.pt'}", "--param", "lr=0", "--param", "weight_decay=0",
                           "--resume"])  # --resume without last.pt: a fresh run, from the init
    assert res.exit_code == 0, res.output
    tuned = torch.load(tmp_path / "tuned" / "best.pt", weights_only=True)
    assert all(torch.equal(start[k], v) for k, v in tuned["state_dict"].items() if v.is_floating_point()
               and "running" not in k)
    assert json.loads((tmp_path / "tuned" / "best.json").read_text())["init"]["sha256"]
    res = cli.invoke(app, [*base, "--out", str(tmp_path / "wide"), *TINY, "--param", "planes=4-4-8-8-8-8-4-8",
                           "--param", f"init={first / 'best.pt'}"])
    assert res.exit_code == 2 and "network widths" in res.output
