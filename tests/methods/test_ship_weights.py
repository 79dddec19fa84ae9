"""Shipping a run's weights: float16 on disk, the same network after loading, the card says so."""

import json

import torch

from mos4d_bench.provenance import file_sha256
from mos4d_bench.training.card import write_model_card
from mos4d_bench.training.ship import main, ship
from mos4d_bench.weights import shipped_names, shipped_weights


def test_half_weights_load_into_the_float32_network_with_their_card(tmp_path):
    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.BatchNorm1d(8))
    run = tmp_path / "run"
    run.mkdir()
    torch.save({"state_dict": net.state_dict(), "settings": {"n_scans": 5}, "step": 7}, run / "best.pt")
    write_model_card(run / "best", {"method": "toy", "steps": 7}, "toy weights")
    (run / "curves.csv").write_text("epoch,val_iou\n1,0.5\n")

    dest = tmp_path / "ship" / "toy" / "toy.pt"  # the model zoo: one folder per model
    record = ship(run, dest, half=True)
    bundle = torch.load(dest, weights_only=True)
    assert bundle["state_dict"]["0.weight"].dtype == torch.float16
    assert bundle["state_dict"]["1.num_batches_tracked"].dtype == torch.int64  # integers stay as they are
    assert bundle["settings"] == {"n_scans": 5} and bundle["step"] == 7
    assert dest.stat().st_size < (run / "best.pt").stat().st_size

    again = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.BatchNorm1d(8))
    again.load_state_dict(bundle["state_dict"])
    assert again[0].weight.dtype == torch.float32
    assert torch.equal(again[0].weight, net[0].weight.half().float())

    card = json.loads((dest.parent / "model_card.json").read_text())
    assert card["steps"] == 7 and card["shipped"] == record
    assert record["sha256"] == file_sha256(dest) and record["source_sha256"] == file_sha256(run / "best.pt")
    assert (dest.parent / "model_card.md").read_text().startswith("# toy weights")
    assert (dest.parent / "curves.csv").read_text().startswith("epoch")
    assert sorted(p.name for p in (tmp_path / "ship").iterdir()) == ["toy"]
    assert shipped_names(tmp_path / "ship") == ["toy.pt"] and shipped_weights("toy", tmp_path / "ship") == str(dest)
    flat = tmp_path / "flat" / "toy.pt"  # outside the zoo's layout: the card and curves beside the file
    ship(run, flat)
    assert sorted(p.name for p in flat.parent.iterdir()) == ["toy.json", "toy.md", "toy.pt", "toy_curves.csv"]


def test_a_run_without_best_pt_is_one_line(tmp_path, capsys):
    assert main([str(tmp_path), str(tmp_path / "x.pt")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no best.pt" in err
