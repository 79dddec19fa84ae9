"""Ship a training run's weights: ``OUT/best.pt`` and its model card next to a method's weights.

    python -m mos4d_bench.training.ship runs/train/mos4d-park methods/mos4d/weights/mos4d_park/mos4d_park.pt --half

A weights file in a folder of its own (``NAME/NAME.pt``, the model zoo's layout, docs/models.md) gets
its card ``NAME/model_card.md`` / ``.json`` and curves ``NAME/curves.csv`` / ``.png``; elsewhere the
card and curves go beside the file (``DEST.md``, ``DEST_curves.csv``).

``--half`` stores floating-point tensors as float16 (half the size in git; methods load them back
into their float32 networks). The shipped file is then what a suite's ``shipped`` entry names and
what tables are computed with, so a fresh clone scores the same cells. The card is the run's own
card plus a ``shipped`` record (source file, both sha256, dtype).

A semantic model's run (``mos4d-bench train semantic-movable``: ``best.pt`` beside ``arch_cfg.yaml``
and ``data_cfg.yaml``) ships as a SalsaNext model folder, the layout ``semantic-movable:weights=DEST``
reads::

    python -m mos4d_bench.training.ship runs/train/semantic-urban baselines/weights/semantic_urban --half

``DEST/SalsaNext_valid_best`` (the weights), ``DEST/arch_cfg.yaml``, ``DEST/data_cfg.yaml``, the card
``DEST/model_card.md`` / ``.json`` and the curves ``DEST/curves.csv`` / ``.png``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path
from typing import Any

from mos4d_bench.provenance import file_sha256
from mos4d_bench.training.card import write_model_card
from mos4d_bench.training.checkpoints import atomic_save


def _halved(value: Any) -> Any:
    import torch

    if isinstance(value, torch.Tensor):
        return value.half() if value.is_floating_point() else value
    if isinstance(value, dict):
        return type(value)((k, _halved(v)) for k, v in value.items())
    if isinstance(value, (list, tuple)):
        return type(value)(_halved(v) for v in value)
    return value


SEMANTIC_FILES = ("arch_cfg.yaml", "data_cfg.yaml")  # beside best.pt: a SalsaNext semantic model's run
FOLDER_WEIGHTS = "SalsaNext_valid_best"  # the release's weights file name, which semantic_salsanext reads


def is_model_folder_run(run: str | Path) -> bool:
    """True for a run whose ``best.pt`` ships as a model folder (a semantic SalsaNext)."""
    return all((Path(run) / name).is_file() for name in SEMANTIC_FILES)


def in_zoo(dest: Path) -> bool:
    """True for a weights file in a folder of its own (``DIR/NAME/NAME.pt``, the model zoo's layout)."""
    return dest.parent.name == dest.stem


def card_base(dest: Path) -> Path:
    """Where a shipped model's card lives (``.md`` / ``.json``): ``model_card`` in its zoo folder or model
    folder, else beside the weights file (``DEST.md``)."""
    if dest.is_dir():
        return dest / "model_card"
    return dest.parent / "model_card" if in_zoo(dest) else dest


def shipped_source_sha256(dest: str | Path) -> str | None:
    """sha256 of the run's ``best.pt`` that shipped weights were made from (their card's record), or None."""
    try:
        record = json.loads(card_base(Path(dest)).with_suffix(".json").read_text()).get("shipped") or {}
    except (OSError, ValueError, AttributeError):
        return None
    source = record.get("source_sha256") if isinstance(record, dict) else None
    return source if isinstance(source, str) else None


def _write_weights(source: Path, dest: Path, half: bool) -> None:
    import torch

    if half:
        atomic_save(_halved(torch.load(source, map_location="cpu", weights_only=True)), dest)
    else:  # the very bytes, so both sha256 agree
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source, dest)


def _card(run: Path) -> tuple[dict[str, Any], str]:
    card_file = run / "best.json"
    card = json.loads(card_file.read_text()) if card_file.is_file() else {}
    md = run / "best.md"
    title = md.read_text().splitlines()[0].lstrip("# ").strip() if md.is_file() else f"weights of {run.name}"
    return card, title


def ship(run: str | Path, dest: str | Path, half: bool = False) -> dict[str, Any]:
    """Write ``run/best.pt`` (float16 with ``half``) to ``dest`` with its card; returns the shipped record.

    A semantic model's run goes to the folder ``dest`` (see the module docstring).
    """
    run, dest = Path(run), Path(dest)
    source = run / "best.pt"
    if not source.is_file():
        raise FileNotFoundError(f"{source}: no best.pt (has the run finished a validation?)")
    if is_model_folder_run(run):
        return ship_folder(run, dest, half)
    _write_weights(source, dest, half)
    record = {"from": str(source), "source_sha256": file_sha256(source), "sha256": file_sha256(dest),
              "dtype": "float16" if half else "as trained"}
    card, title = _card(run)
    write_model_card(card_base(dest), {**card, "shipped": record}, title)
    for suffix in (".csv", ".png"):
        curves = run / f"curves{suffix}"
        if curves.is_file():
            shutil.copyfile(curves, dest.parent / f"curves{suffix}" if in_zoo(dest)
                            else dest.with_name(f"{dest.stem}_curves{suffix}"))
    return record


def ship_folder(run: Path, dest: Path, half: bool = False) -> dict[str, Any]:
    """A semantic run as a SalsaNext model folder: ``SalsaNext_valid_best``, the two YAML files, card, curves."""
    if dest.exists() and not dest.is_dir():
        raise ValueError(f"{dest}: a semantic model ships as a folder (SalsaNext_valid_best, arch_cfg.yaml, "
                         "data_cfg.yaml), and this is a file")
    source, weights = run / "best.pt", dest / FOLDER_WEIGHTS
    dest.mkdir(parents=True, exist_ok=True)
    _write_weights(source, weights, half)
    for name in SEMANTIC_FILES:
        shutil.copyfile(run / name, dest / name)
    record = {"from": str(source), "source_sha256": file_sha256(source), "sha256": file_sha256(weights),
              "dtype": "float16" if half else "as trained", "layout": "SalsaNext model folder",
              "files": {name: file_sha256(dest / name) for name in (FOLDER_WEIGHTS, *SEMANTIC_FILES)}}
    card, title = _card(run)
    write_model_card(card_base(dest), {**card, "shipped": record}, title)
    for suffix in (".csv", ".png"):
        curves = run / f"curves{suffix}"
        if curves.is_file():
            shutil.copyfile(curves, dest / f"curves{suffix}")
    return record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="the training run's output folder (holds best.pt)")
    parser.add_argument("dest", type=Path, help="the weights file to write (e.g. methods/mos4d/weights/NAME.pt); "
                        "for a semantic model's run, the model folder (e.g. baselines/weights/NAME)")
    parser.add_argument("--half", action="store_true", help="store floating-point tensors as float16")
    args = parser.parse_args(argv)
    try:
        record = ship(args.run, args.dest, args.half)
    except (OSError, ValueError) as exc:
        print(f"ship: {exc}", file=sys.stderr)
        return 2
    print(f"shipped {record['from']} -> {args.dest} ({record['dtype']}, sha256 {record['sha256'][:12]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
