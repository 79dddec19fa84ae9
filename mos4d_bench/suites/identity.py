"""A cell's identity: its config, and the fingerprint of the code and weights its numbers depend on.

A finished cell is reused only while both are unchanged; one whose config is the same but
whose code or weights changed is *stale*: re-run on resume, shown as ``stale`` (with the
commit it ran at) when gathered without running. The fingerprint hashes the method's
sources, the reader's and the harness's (:mod:`mos4d_bench.fingerprint`: imports followed
transitively, docstrings and comments ignored), the weights files in its parameters and the
content of the folders they name (an imported prediction folder), except a ``cache`` folder
(:data:`MEMOS`: a memo of the method's outputs, not an input; :func:`method_params` gives each
code fingerprint its own part of it).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mos4d_bench.datasets import available_datasets
from mos4d_bench.fingerprint import code_fingerprint
from mos4d_bench.method import available_methods
from mos4d_bench.provenance import file_sha256
from mos4d_bench.results import read_json, to_jsonable
from mos4d_bench.suites.spec import Cell

HARNESS = "mos4d_bench.runner"  # the env, scorer and loop every cell runs through
# A suite with [maps] also scores each sequence as maps: the code of that evaluation (the modules of
# mos4d_bench.maps it imports; the rest it imports is the cell's code part already) is its `maps` part.
MAP_EVALUATION = "mos4d_bench.maps.units"
MAP_PACKAGE = "mos4d_bench.maps"
IGNORED = ("dir", "role")  # where a cell's folder lives and its part in the claims do not change its numbers
# Parameters that name a memo of the method's own outputs (mos4d's per-step logits, keyed inside by
# the weights, window and sequence), not an input: its content grows as cells run and is absent in a
# clone, so hashing it would make every cell sharing it stale whenever another cell writes to it.
MEMOS = ("cache",)


def _module(target: str | None) -> list[str]:
    return [target.partition(":")[0]] if target else []


def _paths(value: Any, kind: Callable[[Path], bool]) -> list[str]:
    """The strings in a cell's parameters (nested dicts and lists) that name a path of that kind."""
    if isinstance(value, dict):
        return [f for v in value.values() for f in _paths(v, kind)]
    if isinstance(value, list):
        return [f for v in value for f in _paths(v, kind)]
    if isinstance(value, str) and len(value) < 4096 and kind(Path(value)):
        return [value]
    return []


def folder_sha256(folder: str | Path) -> str:
    """sha256 over every file under ``folder`` (relative path and content), in sorted order.

    An imported prediction folder (``predictions:dir=``) is a cell's input like weights are: a
    file rewritten in it must make the cell stale, whatever the folder is called.
    """
    folder = Path(folder)
    digest = hashlib.sha256()
    for path in sorted(p for p in folder.rglob("*") if p.is_file()):
        digest.update(path.relative_to(folder).as_posix().encode() + b"\0" + file_sha256(path).encode() + b"\n")
    return digest.hexdigest()


def map_fingerprint(maps: dict[str, Any]) -> str:
    """The ``maps`` part of a map-scored cell's fingerprint: its evaluation's code and settings (``[maps]``)."""
    code = code_fingerprint([MAP_EVALUATION], within=MAP_PACKAGE)["sha256"]
    return hashlib.sha256(json.dumps({"code": code, **maps}, sort_keys=True).encode()).hexdigest()[:16]


def cell_fingerprint(method: str, format: str, params: dict[str, Any],
                     maps: dict[str, Any] | None = None) -> dict[str, Any]:
    """``{"sha256", "code", "weights"}`` of a method with ``params`` on a dataset format (``weights``: the
    sha256 prefixes of the files its parameters name); with ``maps`` (a ``[maps]`` section) also ``maps``,
    :func:`map_fingerprint`, an input like the weights: when it moves the cell must run again."""
    roots = _module(available_methods().get(method)) + _module(available_datasets().get(format)) + [HARNESS]
    code = code_fingerprint(roots)["sha256"]
    # By content only: the same weights shipped with the package or left in a run folder are the same weights.
    inputs = {k: v for k, v in params.items() if k not in MEMOS}
    weights = sorted({file_sha256(f)[:16] for f in _paths(inputs, Path.is_file)})
    identity: dict[str, Any] = {"code": code, "weights": weights}
    folders = sorted({folder_sha256(f)[:16] for f in _paths(inputs, Path.is_dir)})
    if folders:  # only cells reading a folder (imported predictions) carry the key: other digests stay as they were
        identity["folders"] = folders
    if maps is not None:  # only map-scored cells carry it, likewise
        identity["maps"] = map_fingerprint(maps)
    digest = hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()
    extra = {k: identity[k] for k in ("folders", "maps") if k in identity}
    return {"sha256": digest[:16], "code": code[:16], "weights": weights, **extra}


def method_params(cell: Cell) -> dict[str, Any]:
    """A cell's parameters as its method receives them: a memo folder gets a subfolder per code fingerprint.

    The method keys its memo by weights, window and sequence, not by its own code, so without
    this a re-run after a change to the engine or the network would be served the outputs the
    old code computed and record them under the new code's fingerprint.
    """
    params = dict(cell.params)
    code = cell.fingerprint.get("code")
    for key in MEMOS:
        if params.get(key) and code:
            params[key] = str(Path(params[key]) / f"code-{code}")
    return params


def _key(config: dict[str, Any], ignore: tuple[str, ...]) -> str:
    text = json.dumps(to_jsonable({k: v for k, v in config.items() if k not in ignore}), sort_keys=True)
    if config.get("dir"):  # paths made from the suite's `{out}` move with it
        text = text.replace(json.dumps(str(Path(config["dir"]).parent))[1:-1], "{out}")
    return text


def same_config(a: dict[str, Any], b: dict[str, Any], ignore: tuple[str, ...] = IGNORED) -> bool:
    """Same cell config (:meth:`~mos4d_bench.suites.spec.Cell.to_dict`, or one read back from a record),
    wherever its folder lives now (a moved output folder still resumes)."""
    return _key(a, ignore) == _key(b, ignore)


def cell_state(cell: Cell) -> tuple[str, dict[str, Any] | None]:
    """(``ok`` | ``stale`` | ``failed`` | ``not run``, the summary when there is one)."""
    folder = cell.folder
    try:
        summary = read_json(folder / "summary.json") if (folder / "summary.json").is_file() else None
    except (OSError, ValueError):
        summary = None
    if summary is not None and summary.get("status") == "ok":
        ran, config = summary.get("cell", {}), cell.to_dict()
        if same_config(ran, config):
            return "ok", summary
        if same_config(ran, config, IGNORED + ("fingerprint", "models")):
            return "stale", summary
    if (folder / "error.json").is_file():
        return "failed", None
    return "not run", None
