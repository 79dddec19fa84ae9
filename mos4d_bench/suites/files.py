"""Suites: versioned TOML files naming a dataset, methods and a parameter grid; cells run in isolation.

Schema (``suites/NAME.toml``)::

    name = "smoke"                 # required
    version = 1                    # required; bump it when scoring or data change
    description = "..."            # optional
    include = "base.toml"          # optional: start from that file (relative to this one), override here

    [dataset]
    format = "semantickitti"       # a name in mos4d_bench.datasets.DATASETS
    root = "data/kitti"            # relative to the working directory; or instead:
    synthetic = { domain = "urban", sensor = "hdl64", preset = "tiny" }   # the cached synthetic default
    sequences = ["08"]             # or a split of the synthetic benchmark: "train", "val", "test"
    frames = [0, 100]              # optional (start, stop), stop exclusive; or per sequence:
                                   # frames = { "02" = [22300, 24300], "03" = [3100, 3600] }
    options = {}                   # optional reader keyword arguments
    poses = "file"                 # optional pose source (mos4d_bench.datasets.poses); a list is a grid
                                   # axis: every method runs with each, cells named NAME_poses=SOURCE

    [evaluation]
    min_range = 0.0                # metres from the sensor
    max_range = 50.0               # points at or beyond do not count; inf by default

    [run]
    seed = 0
    export_predictions = false
    submission_zip = false         # with export_predictions: CELL/submission.zip for a benchmark server

    [[methods]]                    # one entry per method
    name = "random"
    label = "random"               # optional: the cell name's prefix (default: name)
    role = "baseline"              # optional: its part in the claims the suite serves (mos4d_bench.report.claims)
    params = { seed = 0 }          # fixed parameters
    grid = { p = [0.05, 0.1] }     # cartesian product over these; one cell per combination
    optional_params = { cache = "{out}/cache" }   # passed only if the method's constructor takes them

    [train.NAME]                   # a model the suite needs and the command that trains it;
    method = "mos4d"               # methods use it as params = { weights = "{train.NAME}" }
    ...                            # (schema and weight lookup: mos4d_bench.suites.models)

    [report]                       # how `mos4d-bench leaderboard` shows the suite (mos4d_bench.report)
    title = "Table I"
    columns = ["cell", "iou_final", "iou_online", "latency_ms_p50"]

Strings in ``params``, ``grid`` and ``optional_params`` may hold ``{train.NAME}`` (that model's
weights file) and ``{out}`` (the suite's output folder).
Tables merge key by key over an ``include``; ``methods`` replaces the included list.
A cell is one method with one parameter set over all the suite's sequences; IoU is
accumulated over their scans. Cells run in :mod:`mos4d_bench.suites.cells`.
"""

from __future__ import annotations

import copy
import fnmatch
import inspect
import itertools
import re
from pathlib import Path
from typing import Any

from mos4d_bench.datasets.synthetic import cached_root, default_root
from mos4d_bench.method import method_class
from mos4d_bench.suites.identity import cell_fingerprint
from mos4d_bench.suites.models import substitute
from mos4d_bench.suites.schema import SuiteError, parse_suite
from mos4d_bench.suites.spec import Cell, CellData, Evaluation

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib


def suites_dir() -> Path:
    """The repository's ``suites/`` folder (next to the package in a source checkout), else ``./suites``."""
    here = Path(__file__).resolve().parents[2] / "suites"
    return here if here.is_dir() else Path.cwd() / "suites"


def find_suite(name: str | Path, folder: str | Path | None = None) -> Path:
    """A suite file: a path, or a name in ``folder`` (default: the repository's ``suites/``).

    A name may be given with or without ``.toml``.
    """
    folder = Path(folder) if folder else suites_dir()
    for candidate in (Path(name), folder / str(name), folder / f"{name}.toml"):
        if candidate.is_file():
            return candidate
    known = ", ".join(sorted(p.stem for p in folder.glob("*.toml")))
    raise SuiteError(f"no suite {str(name)!r} (nor in {folder}; known: {known or 'none'})")


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _read(path: Path, chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    path = path.resolve()
    if path in chain:
        raise SuiteError(f"{path}: include cycle ({' -> '.join(p.name for p in chain + (path,))})")
    try:
        raw = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise SuiteError(f"{path}: no such suite file") from None
    except tomllib.TOMLDecodeError as exc:
        raise SuiteError(f"{path}: not valid TOML ({exc})") from None
    include = raw.pop("include", None)
    if include is None:
        return raw
    return _merge(_read(path.parent / include, chain + (path,)), raw)


def load_suite(path: str | Path) -> dict[str, Any]:
    """Read a suite (resolving ``include``), check it, and fill in defaults."""
    path = Path(path)
    return parse_suite(_read(path), str(path), path=str(path.resolve())).to_dict()


def check_suite(suite: dict[str, Any], where: str = "<suite>") -> dict[str, Any]:
    """Check a suite given as a dict (the parsed TOML) and fill in defaults (:mod:`mos4d_bench.suites.schema`)."""
    return parse_suite(suite, where).to_dict()


def _accepted(method: str, names: dict[str, Any]) -> dict[str, Any]:
    """The optional parameters a method's constructor takes (all of them if it takes ``**kwargs``)."""
    try:
        signature = inspect.signature(method_class(method))  # the constructor; () when it takes nothing
    except (ValueError, ImportError, TypeError):
        return {}
    params = signature.parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return dict(names)
    return {k: v for k, v in names.items() if k in params}


def resolve_root(dataset: dict[str, Any], data: str | Path | None = None, build: bool = True) -> str:
    """The dataset root: ``--data`` first, then ``root``, then the synthetic default (built once, cached;
    with ``build=False`` only its place in the cache, so that nothing is generated)."""
    if data is not None:
        return str(Path(data).resolve())
    if dataset.get("root"):
        return str(Path(dataset["root"]).expanduser().resolve())
    if dataset.get("synthetic") is not None:
        return str((default_root if build else cached_root)(**dataset["synthetic"]))
    raise SuiteError("[dataset] needs `root` or `synthetic` (or pass --data ROOT)")


def slug(text: str) -> str:
    """A name safe in a file name: ``'a b/c'`` -> ``'a-b-c'``."""
    return re.sub(r"[^A-Za-z0-9._=+-]+", "-", text).strip("-")


def expand_cells(suite: dict[str, Any], out: str | Path, data: str | Path | None = None,
                 resolve: bool = True) -> list[Cell]:
    """One :class:`~mos4d_bench.suites.spec.Cell` per method and grid combination (and pose source).

    ``resolve=False`` builds no synthetic world (its root is where the cache would hold it):
    enough to know the cells, their folders and fingerprints, as ``leaderboard --check`` and
    ``--gather-only`` do.
    """
    out = Path(out).resolve()
    ds, ev, run = suite["dataset"], suite["evaluation"], suite["run"]
    root = resolve_root(ds, data, build=resolve)
    # The pose source: absent (the format's own, and configs as before), one source, or a list (an axis).
    pose_axis = ds.get("poses") if isinstance(ds.get("poses"), list) else [ds.get("poses")]
    cells, seen = [], set()
    for m, poses in itertools.product(suite["methods"], pose_axis):
        grid = m.get("grid") or {}
        keys = sorted(grid)
        optional = _accepted(m["name"], m["optional_params"]) if m.get("optional_params") else {}
        for combo in itertools.product(*(grid[k] for k in keys)):
            varied = dict(zip(keys, combo))
            used: dict[str, Any] = {}
            params = substitute({**optional, **(m.get("params") or {}), **varied}, suite, out, used)
            axis = [f"poses={poses}"] if len(pose_axis) > 1 else []
            cid = slug("_".join([m.get("label") or m["name"], *(f"{k}={v}" for k, v in varied.items()), *axis]))
            if cid in seen:
                raise SuiteError(f"{suite['path']}: two cells named {cid!r}; give one of the methods a `label`")
            seen.add(cid)
            data_spec = CellData(format=ds.get("format"), sequences=copy.deepcopy(ds.get("sequences")),
                                 frames=copy.deepcopy(ds.get("frames")), root=root,
                                 options=copy.deepcopy(ds.get("options") or {}), poses=poses)
            cells.append(Cell(
                id=cid, dir=str(out / cid), method=m["name"], params=params, dataset=data_spec,
                evaluation=Evaluation(ev["min_range"], ev["max_range"], tuple(ev)), seed=run["seed"],
                export_predictions=bool(run["export_predictions"]), suite_name=suite["name"],
                suite_version=suite["version"], role=m.get("role") or None,
                models={name: status.record() for name, status in used.items()},
                submission_zip=bool(run.get("submission_zip")),
                fingerprint=cell_fingerprint(m["name"], ds.get("format"), params)))
    return cells


def choose_cells(cells: list[Cell], patterns: list[str] | None) -> list[Cell]:
    """The cells whose id matches one of ``patterns`` (shell-style, e.g. ``mos4d*``); all when None.

    A pattern that matches no cell is an error naming the cells there are, so a typo does not
    silently run nothing.
    """
    if not patterns:
        return cells
    for pattern in patterns:
        if not any(fnmatch.fnmatchcase(c.id, pattern) for c in cells):
            raise SuiteError(f"--cells {pattern!r} matches no cell (cells: {', '.join(c.id for c in cells)})")
    return [c for c in cells if any(fnmatch.fnmatchcase(c.id, p) for p in patterns)]


def models_of(cells: list[Cell]) -> list[str]:
    """The ``[train]`` models the cells use, in order of first use."""
    return list(dict.fromkeys(name for c in cells for name in c.models))


def chosen_models(suite: dict[str, Any], out: str | Path, data: str | Path | None,
                  patterns: list[str] | None) -> list[str] | None:
    """The models the cells matching ``patterns`` use (checking the patterns first, building no world);
    None, meaning every model the suite uses, without patterns."""
    if not patterns:
        return None
    return models_of(choose_cells(expand_cells(suite, out, data, resolve=False), patterns))
