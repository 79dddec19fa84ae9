"""The suite schema, checked: a suite file read (``include`` resolved) and made into a
:class:`~mos4d_bench.suites.spec.Suite`, every key known, every default filled, here and nowhere else.

``docs/suite-schema.md`` describes the schema these functions check. A bad file fails when it is
loaded (:func:`load_suite`), with a :class:`SuiteError` naming the file and the key, before anything
runs; :func:`parse_suite` checks a table made in code the same way.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from mos4d_bench.datasets.synthetic import SPLITS
from mos4d_bench.scoring.bootstrap import Bootstrap
from mos4d_bench.suites.spec import (
    DEFAULT_COLUMNS,
    Compare,
    DatasetSpec,
    Evaluation,
    MapSpec,
    MapView,
    MethodSpec,
    ModelSpec,
    Paired,
    ReportSpec,
    RunSpec,
    Suite,
    Sweep,
    referenced,
)

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

TOP_KEYS = {"name", "version", "description", "include", "dataset", "evaluation", "run", "methods", "path",
            "train", "report", "maps"}
DATASET_KEYS = {"format", "root", "synthetic", "sequences", "frames", "options", "poses", "split"}
EVALUATION_KEYS = {"min_range", "max_range"}
RUN_KEYS = {"seed", "export_predictions", "submission_zip"}
METHOD_KEYS = {"name", "label", "params", "grid", "optional_params", "role"}
TRAIN_KEYS = {"method", "data", "format", "train", "val", "out", "seed", "epochs", "params", "shipped", "description",
              "poses"}
TRAIN_REQUIRED = ("method", "data", "train", "val", "out")
REPORT_KEYS = {"title", "paper", "columns", "sweep", "compare", "leaderboard", "order", "claims", "split", "bootstrap",
               "published", "paired", "chosen_on", "by_range", "rank_by", "map_view"}
MAPS_KEYS = {"block", "match"}
MAP_VIEW_KEYS = {"cell", "sequence", "unit"}
SWEEP_KEYS = {"x", "y", "series", "xlabel", "ylabel"}
COMPARE_KEYS = {"suite", "label", "columns"}
PAIRED_KEYS = {"axis", "reference"}
BOOTSTRAP_KEYS = {"block", "resamples", "level", "seed"}


class SuiteError(ValueError):
    """A suite file that cannot be run; the message names the file and the key."""


def _table(value: Any, where: str, what: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise SuiteError(f"{where}: {what} must be a table, got {value!r}")
    return value


def _known(table: Any, keys: set[str], where: str, what: str = "") -> dict[str, Any]:
    """``table``, when it is one and has only known keys (``what``: which, for the message)."""
    unknown = set(_table(table, where, what or "a suite")) - keys
    if unknown:
        raise SuiteError(f"{where}: unknown {what + ' ' if what else ''}keys {sorted(unknown)} "
                         f"(known: {sorted(keys)})")
    return table


def _dataset(dataset: dict[str, Any], where: str) -> DatasetSpec:
    """Check ``[dataset]`` and normalise it in place (a split's name becomes its sequences)."""
    if set(_table(dataset, where, "[dataset]")) - DATASET_KEYS:
        raise SuiteError(f"{where}: unknown [dataset] keys {sorted(set(dataset) - DATASET_KEYS)}")
    if not dataset.get("sequences"):
        raise SuiteError(f"{where}: [dataset] needs `sequences`")
    if isinstance(dataset["sequences"], str):  # a split of the synthetic benchmark: "train", "val", "test"
        if dataset.get("synthetic") is None or dataset["sequences"] not in SPLITS:
            raise SuiteError(f"{where}: [dataset] sequences = {dataset['sequences']!r} names a split, which only a "
                             f"synthetic dataset has ({', '.join(SPLITS)}); otherwise list the sequence ids")
        dataset["split"] = dataset["sequences"]
        dataset["sequences"] = list(SPLITS[dataset["sequences"]])
    dataset["sequences"] = [str(s) for s in dataset["sequences"]]
    frames = dataset.get("frames")
    if isinstance(frames, dict):
        dataset["frames"] = frames = {str(k): v for k, v in frames.items()}
        if set(frames) - set(dataset["sequences"]):
            extra = sorted(set(frames) - set(dataset["sequences"]))
            raise SuiteError(f"{where}: [dataset] frames name sequences {extra} that are not in `sequences`")
    dataset.setdefault("format", "semantickitti")
    return DatasetSpec(sequences=list(dataset["sequences"]), format=dataset["format"], root=dataset.get("root"),
                       synthetic=dataset.get("synthetic"), frames=dataset.get("frames"),
                       options=dataset.get("options") or {}, poses=dataset.get("poses"), split=dataset.get("split"))


def _method(m: Any, i: int, where: str) -> MethodSpec:
    if not isinstance(m, dict) or "name" not in m or set(m) - METHOD_KEYS:
        raise SuiteError(f"{where}: methods[{i}] needs `name` and may have only {sorted(METHOD_KEYS)}, "
                         f"got {sorted(m) if isinstance(m, dict) else m!r}")
    for key, values in (m.get("grid") or {}).items():
        if not isinstance(values, list) or not values:
            raise SuiteError(f"{where}: methods[{i}] grid `{key}` must be a non-empty list")
    return MethodSpec(name=m["name"], label=m.get("label") or None, role=m.get("role") or None,
                      params=m.get("params") or {}, grid=m.get("grid") or {},
                      optional_params=m.get("optional_params") or {})


def parse_model(name: str, section: Any, where: str = "<suite>") -> ModelSpec:
    """A ``[train.NAME]`` section, checked."""
    if not isinstance(section, dict):
        raise SuiteError(f"{where}: [train.{name}] must be a table")
    unknown = set(section) - TRAIN_KEYS
    if unknown:
        raise SuiteError(f"{where}: [train.{name}] unknown keys {sorted(unknown)} (known: {sorted(TRAIN_KEYS)})")
    missing = [k for k in TRAIN_REQUIRED if k not in section]
    if missing:
        raise SuiteError(f"{where}: [train.{name}] needs {missing}")
    return ModelSpec(name=name, method=section["method"], data=str(section["data"]),
                     train=[str(s) for s in section["train"]], val=[str(s) for s in section["val"]],
                     out=str(section["out"]), format=section.get("format", "semantickitti"),
                     seed=int(section.get("seed", 0)), epochs=section.get("epochs"),
                     params=dict(section.get("params") or {}), poses=str(section.get("poses", "file")),
                     shipped=section.get("shipped") or None, description=section.get("description"))


def _train(sections: Any, methods: list[MethodSpec], where: str) -> dict[str, ModelSpec]:
    if not isinstance(sections, dict):
        raise SuiteError(f"{where}: `train` must be a table of [train.NAME] sections")
    models = {name: parse_model(name, section, where) for name, section in sections.items()}
    for name in referenced(methods):
        if name not in models:
            raise SuiteError(f"{where}: {{train.{name}}} is used but there is no [train.{name}] section "
                             f"(have: {sorted(models) or 'none'})")
    return models


def _part(table: dict[str, Any], key: str, keys: set[str], where: str) -> dict[str, Any] | None:
    """A ``[report]`` sub-table, checked; None when absent or empty."""
    value = table.get(key)
    return _known(value, keys, where, f"[report] {key}") if value else None


def parse_report(table: dict[str, Any], title: str, where: str = "<suite>") -> ReportSpec:
    """``[report]``, checked, with its defaults (``title``: the suite's name and version)."""
    _known(table, REPORT_KEYS, where, "[report]")
    published = table.get("published")
    if published in (None, False, ""):
        published = None
    elif not isinstance(published, str):
        raise SuiteError(f"{where}: [report] published must name a published table or be false, got {published!r}")
    sweep, compare, paired, view = (_part(table, k, keys, where) for k, keys in
                                    (("sweep", SWEEP_KEYS), ("compare", COMPARE_KEYS), ("paired", PAIRED_KEYS),
                                     ("map_view", MAP_VIEW_KEYS)))
    boot = _known(table.get("bootstrap") or {}, BOOTSTRAP_KEYS, where, "[report] bootstrap")
    try:
        return ReportSpec(
            title=table.get("title", title), columns=list(table.get("columns", DEFAULT_COLUMNS)),
            paper=table.get("paper"), leaderboard=bool(table.get("leaderboard")), order=table.get("order", 1000),
            claims=list(table.get("claims") or []), split=table.get("split"), chosen_on=table.get("chosen_on"),
            sweep=Sweep(x=sweep["x"], y=sweep.get("y", "iou_final"), series=list(sweep.get("series", [])),
                        xlabel=sweep.get("xlabel", sweep["x"]), ylabel=sweep.get("ylabel")) if sweep else None,
            compare=Compare(suite=compare["suite"], label=compare.get("label", "base"),
                            columns=list(compare.get("columns", ["iou_final"]))) if compare else None,
            paired=Paired(axis=str(paired["axis"]), reference=str(paired["reference"])) if paired else None,
            bootstrap=Bootstrap(**boot), published=published, by_range=bool(table.get("by_range", False)),
            rank_by=str(table.get("rank_by", "iou_final")),
            map_view=MapView(cell=str(view["cell"]), sequence=str(view["sequence"]), unit=int(view.get("unit", 0)))
            if view else None)
    except KeyError as exc:
        raise SuiteError(f"{where}: [report] needs {exc} in its table") from None


def _maps(table: Any, where: str) -> MapSpec | None:
    """``[maps]``, checked: scans per map (an integer >= 1) and the match distance (m, > 0)."""
    if table is None:
        return None
    _known(table, MAPS_KEYS, where, "[maps]")
    spec = MapSpec(**table)
    if not isinstance(spec.block, int) or isinstance(spec.block, bool) or spec.block < 1:
        raise SuiteError(f"{where}: [maps] block must be a whole number of scans >= 1, got {spec.block!r}")
    if not isinstance(spec.match, (int, float)) or not spec.match > 0:
        raise SuiteError(f"{where}: [maps] match must be a distance > 0 (m), got {spec.match!r}")
    return MapSpec(block=spec.block, match=float(spec.match))


def parse_suite(table: dict[str, Any], where: str = "<suite>", path: str | None = None) -> Suite:
    """Check a suite's table (the parsed TOML, ``include`` resolved) and fill in its defaults.

    ``where`` names the suite in errors and is its ``path`` unless the table has one or ``path`` is
    given. The table is not changed: :meth:`Suite.to_dict` gives the normalised copy.
    """
    table = copy.deepcopy(_known(table, TOP_KEYS, where))
    for key in ("name", "version"):
        if key not in table:
            raise SuiteError(f"{where}: missing `{key}`")
    if not isinstance(table["version"], int):
        raise SuiteError(f"{where}: `version` must be an integer, got {table['version']!r}")
    dataset = _dataset(table.setdefault("dataset", {}), where)
    ev = _known(table.setdefault("evaluation", {}), EVALUATION_KEYS, where, "[evaluation]")
    ev.setdefault("min_range", 0.0)
    ev.setdefault("max_range", float("inf"))
    run = _known(table.setdefault("run", {}), RUN_KEYS, where, "[run]")
    run.setdefault("seed", 0)
    run.setdefault("export_predictions", False)
    if not table.get("methods"):
        raise SuiteError(f"{where}: no [[methods]]")
    methods = [_method(m, i, where) for i, m in enumerate(table["methods"])]
    train = _train(table.get("train") or {}, methods, where)
    title = f"{table['name']} v{table['version']}"
    report = parse_report(table.get("report") or {}, title, where)
    table.setdefault("path", where)
    if path is not None:
        table["path"] = path
    return Suite(name=table["name"], version=table["version"], path=str(table["path"]), dataset=dataset,
                 evaluation=Evaluation(ev["min_range"], ev["max_range"], tuple(ev)),
                 run=RunSpec(seed=run["seed"], export_predictions=bool(run["export_predictions"]),
                             submission_zip=bool(run.get("submission_zip"))),
                 methods=methods, train=train, report=report, description=table.get("description"),
                 maps=_maps(table.get("maps"), where),
                 table=copy.deepcopy(table))  # apart from the specs' own values: neither changes the other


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


def load_suite(path: str | Path) -> Suite:
    """Read a suite file (resolving ``include``), check it, and fill in its defaults."""
    path = Path(path)
    return parse_suite(_read(path), str(path), path=str(path.resolve()))
