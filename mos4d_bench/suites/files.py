"""Suites: versioned TOML files naming a dataset, methods and a parameter grid, expanded into cells.

The file's schema is described in ``docs/suite-schema.md`` and checked by
:mod:`mos4d_bench.suites.schema` (:func:`load_suite`), which gives a typed
:class:`~mos4d_bench.suites.spec.Suite`. Here: finding a suite file, and :func:`expand_cells`,
one :class:`~mos4d_bench.suites.spec.Cell` per method and parameter set over all the suite's
sequences (IoU is accumulated over their scans). Cells run in :mod:`mos4d_bench.suites.cells`.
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
from mos4d_bench.suites.schema import SuiteError, load_suite
from mos4d_bench.suites.spec import Cell, CellData, DatasetSpec, Suite

__all__ = ["SuiteError", "choose_cells", "chosen_models", "expand_cells", "find_suite", "load_suite", "models_of",
           "resolve_root", "slug", "suites_dir"]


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


def resolve_root(dataset: DatasetSpec, data: str | Path | None = None, build: bool = True) -> str:
    """The dataset root: ``--data`` first, then ``root``, then the synthetic default (built once, cached;
    with ``build=False`` only its place in the cache, so that nothing is generated)."""
    if data is not None:
        return str(Path(data).resolve())
    if dataset.root:
        return str(Path(dataset.root).expanduser().resolve())
    if dataset.synthetic is not None:
        return str((default_root if build else cached_root)(**dataset.synthetic))
    raise SuiteError("[dataset] needs `root` or `synthetic` (or pass --data ROOT)")


def slug(text: str) -> str:
    """A name safe in a file name: ``'a b/c'`` -> ``'a-b-c'``."""
    return re.sub(r"[^A-Za-z0-9._=+-]+", "-", text).strip("-")


def expand_cells(suite: Suite, out: str | Path, data: str | Path | None = None, resolve: bool = True) -> list[Cell]:
    """One :class:`~mos4d_bench.suites.spec.Cell` per method, grid combination and pose source.

    ``resolve=False`` builds no synthetic world (its root is where the cache would hold it):
    enough to know the cells, their folders and fingerprints, as ``leaderboard --check`` and
    ``--gather-only`` do.
    """
    out = Path(out).resolve()
    ds, run = suite.dataset, suite.run
    root = resolve_root(ds, data, build=resolve)
    # The pose source: absent (the format's own, and configs as before), one source, or a list (an axis).
    pose_axis = ds.pose_axis
    cells, seen = [], set()
    for m, poses in itertools.product(suite.methods, pose_axis):
        keys = sorted(m.grid)
        optional = _accepted(m.name, m.optional_params) if m.optional_params else {}
        for combo in itertools.product(*(m.grid[k] for k in keys)):
            varied = dict(zip(keys, combo))
            used: dict[str, Any] = {}
            params = substitute({**optional, **m.params, **varied}, suite, out, used)
            axis = [f"poses={poses}"] if len(pose_axis) > 1 else []
            cid = slug("_".join([m.label or m.name, *(f"{k}={v}" for k, v in varied.items()), *axis]))
            if cid in seen:
                raise SuiteError(f"{suite.path}: two cells named {cid!r}; give one of the methods a `label`")
            seen.add(cid)
            data_spec = CellData(format=ds.format, sequences=list(ds.sequences), frames=copy.deepcopy(ds.frames),
                                 root=root, options=copy.deepcopy(ds.options), poses=poses)
            cells.append(Cell(
                id=cid, dir=str(out / cid), method=m.name, params=params, dataset=data_spec,
                evaluation=suite.evaluation, seed=run.seed, export_predictions=run.export_predictions,
                suite_name=suite.name, suite_version=suite.version, role=m.role,
                models={name: status.record() for name, status in used.items()}, submission_zip=run.submission_zip,
                maps=suite.maps,
                fingerprint=cell_fingerprint(m.name, ds.format, params,
                                             suite.maps.to_dict() if suite.maps else None)))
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


def chosen_models(suite: Suite, out: str | Path, data: str | Path | None,
                  patterns: list[str] | None) -> list[str] | None:
    """The models the cells matching ``patterns`` use (checking the patterns first, building no world);
    None, meaning every model the suite uses, without patterns."""
    if not patterns:
        return None
    return models_of(choose_cells(expand_cells(suite, out, data, resolve=False), patterns))
