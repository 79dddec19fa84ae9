"""``train``: fit a learned method's weights through its trainer (the method class's ``trainer``)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from mos4d_bench.cli.app import app
from mos4d_bench.cli.common import POSES_HELP, sequence_ids, user_errors
from mos4d_bench.method import parse_value
from mos4d_bench.training import TrainConfig, trainer


def parse_params(items: list[str]) -> dict:
    params = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise typer.BadParameter(f"--param {item!r} is not key=value")
        params[key.strip()] = parse_value(value)
    return params


@app.command()
@user_errors
def train(
    method: str = typer.Argument(..., help="Method to train (one with a trainer: mos4d, lmnet, semantic-movable)."),
    data: Path = typer.Option(..., "--data", help="Dataset root (the folder holding sequences/)."),
    train_ids: str = typer.Option("00,01,02,03", "--train", help="Training sequences, comma-separated."),
    val_ids: str = typer.Option("08", "--val", help="Validation sequences, comma-separated."),
    out: Path = typer.Option(..., "--out", help="Run folder: checkpoints, curves, model card, caches."),
    seed: int = typer.Option(0, "--seed", help="Seed of every random number generator."),
    resume: bool = typer.Option(False, "--resume", help="Continue from OUT/last.pt when it exists."),
    epochs: int | None = typer.Option(None, "--epochs", help="Total epochs (default: the trainer's)."),
    format: str = typer.Option("semantickitti", "--format", "-f", help="Dataset format."),
    param: list[str] = typer.Option([], "--param", "-p", help="Trainer option key=value (repeatable)."),
    poses: str = typer.Option("file", "--poses", help=POSES_HELP),
) -> None:
    """Train METHOD; best weights go to OUT/best.pt with a model card OUT/best.md and .json."""
    config = TrainConfig(method=method, data=data, train=sequence_ids(train_ids), val=sequence_ids(val_ids), out=out,
                         seed=seed, resume=resume, epochs=epochs, format=format, params=parse_params(param),
                         poses=poses)
    card = trainer(method)(config)
    # The headline figures of every trainer's card (mos4d, lmnet, semantic-movable); the card has the rest.
    keys = ("finished", "val_iou_online", "val_iou_points_knn", "val_iou_pixels", "val_miou_points_knn",
            "val_miou_pixels", "val_moving_iou_points", "training_time_s")
    typer.echo(json.dumps({k: card.get(k) for k in keys if k in card} or card, default=str))
