"""What a suite is made of, as typed specs: the suite and its parts, and the cells it expands into.

A :class:`Suite` holds its :class:`DatasetSpec`, :class:`Evaluation`, :class:`RunSpec`, its
:class:`MethodSpec` entries, the :class:`ModelSpec` of each ``[train.NAME]`` section and its
:class:`ReportSpec`. They are made, checked and given their defaults in one place,
:mod:`mos4d_bench.suites.schema` (the schema itself: ``docs/suite-schema.md``).

A :class:`Cell` is one method with one parameter set over the suite's sequences
(:func:`~mos4d_bench.suites.files.expand_cells`). What goes to disk or into a hash is its
:meth:`Cell.to_dict`, the config cells have always recorded, key for key; :meth:`Suite.to_dict`
is the suite's table with its defaults filled, as ``suite.json`` records it.
"""

from __future__ import annotations

import copy
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mos4d_bench.scoring.bootstrap import Bootstrap

DEFAULT_COLUMNS = ["rank", "cell", "iou_final", "iou_online", "precision", "recall", "latency_ms_p50", "hz", "status"]
REF = re.compile(r"\{train\.([A-Za-z0-9_-]+)\}")  # a parameter naming a [train.NAME] model's weights


def frames_of(frames: Any, sequence: str) -> Any:
    """A sequence's frame range: the one range for all, or its entry of a per-sequence table."""
    return frames.get(str(sequence)) if isinstance(frames, dict) else frames


@dataclass(frozen=True)
class DatasetSpec:
    """``[dataset]``: the reader, where the data lies, which sequences and frames."""

    sequences: list[str]
    format: str = "semantickitti"
    root: str | None = None
    synthetic: dict[str, Any] | None = None
    frames: Any = None  # [start, stop], or {sequence: [start, stop]}
    options: dict[str, Any] = field(default_factory=dict)
    poses: str | list[str] | None = None  # a list is a grid axis
    split: str | None = None  # the synthetic split ``sequences`` named

    @property
    def pose_axis(self) -> list[str | None]:
        """The pose sources the cells run with: the list, or the one source (None: the format's own)."""
        return list(self.poses) if isinstance(self.poses, list) else [self.poses]

    def frames_of(self, sequence: str) -> Any:
        return frames_of(self.frames, sequence)


@dataclass(frozen=True)
class Evaluation:
    """``[evaluation]``: the range of the points that count; :meth:`to_dict` is the cells' config."""

    min_range: float = 0.0
    max_range: float | None = float("inf")
    order: tuple[str, ...] = field(default=("min_range", "max_range"), repr=False, compare=False)

    def to_dict(self) -> dict[str, Any]:
        return {key: getattr(self, key) for key in self.order}


@dataclass(frozen=True)
class RunSpec:
    """``[run]``: the seed and what the cells write besides their scores."""

    seed: int = 0
    export_predictions: bool = False
    submission_zip: bool = False


@dataclass(frozen=True)
class MapSpec:
    """``[maps]``: each sequence also scored as maps of ``block`` scans (:mod:`mos4d_bench.maps.units`)."""

    block: int = 40
    match: float = 0.05

    def to_dict(self) -> dict[str, Any]:
        return {"block": self.block, "match": self.match}


@dataclass(frozen=True)
class MethodSpec:
    """One ``[[methods]]`` entry: a method, its fixed parameters and the grid of its cells."""

    name: str
    label: str | None = None
    role: str | None = None
    params: dict[str, Any] = field(default_factory=dict)
    grid: dict[str, list[Any]] = field(default_factory=dict)
    optional_params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ModelSpec:
    """A ``[train.NAME]`` section: a model the suite needs and the training command that makes it."""

    name: str
    method: str
    data: str
    train: list[str]
    val: list[str]
    out: str
    format: str = "semantickitti"
    seed: int = 0
    epochs: int | None = None
    params: dict[str, Any] = field(default_factory=dict)
    poses: str = "file"
    shipped: str | None = None
    description: str | None = None


@dataclass(frozen=True)
class Sweep:
    """``[report] sweep``: a line plot of ``y`` against parameter ``x``, one line per ``series`` combination."""

    x: str
    y: str = "iou_final"
    series: list[str] = field(default_factory=list)
    xlabel: str | None = None
    ylabel: str | None = None

    @property
    def keys(self) -> list[str]:
        """The parameters it plots."""
        return [self.x, *self.series]


@dataclass(frozen=True)
class Compare:
    """``[report] compare``: another suite's values of the same cells beside these, and the change."""

    suite: str
    label: str = "base"
    columns: list[str] = field(default_factory=lambda: ["iou_final"])


@dataclass(frozen=True)
class Paired:
    """``[report] paired``: every cell minus the one that differs only in ``axis`` (set to ``reference``)."""

    axis: str
    reference: str


@dataclass(frozen=True)
class MapView:
    """``[report] map_view``: the bird's-eye picture of one cell's map (a unit of one sequence)."""

    cell: str
    sequence: str
    unit: int = 0


@dataclass(frozen=True)
class ReportSpec:
    """``[report]``: how ``mos4d-bench leaderboard`` shows the suite, and the claims it serves."""

    title: str = ""
    columns: list[str] = field(default_factory=lambda: list(DEFAULT_COLUMNS))
    paper: str | None = None
    sweep: Sweep | None = None
    compare: Compare | None = None
    paired: Paired | None = None
    leaderboard: bool = False
    order: int = 1000
    claims: list[str] = field(default_factory=list)
    split: str | None = None
    chosen_on: str | None = None
    bootstrap: Bootstrap = field(default_factory=Bootstrap)
    published: str | None = None  # a table of mos4d_bench/data/published_v1.toml
    by_range: bool = False  # also a table by range bin (IoU_MOS, precision, recall, fp_static_share)
    rank_by: str = "iou_final"  # the column the cells are ranked by (descending)
    map_view: MapView | None = None


@dataclass(frozen=True)
class Suite:
    """A checked suite: :func:`~mos4d_bench.suites.files.load_suite` reads one from its file,
    :func:`~mos4d_bench.suites.schema.parse_suite` makes one from a table."""

    name: str
    version: int
    path: str
    dataset: DatasetSpec
    evaluation: Evaluation
    run: RunSpec
    methods: list[MethodSpec]
    train: dict[str, ModelSpec]
    report: ReportSpec
    description: str | None = None
    table: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)  # the checked table
    maps: MapSpec | None = None

    @property
    def stem(self) -> str:
        """The file's name without ``.toml``: what its run folder and tables are called."""
        return Path(self.path).stem

    @property
    def title(self) -> str:
        return f"{self.name} v{self.version}"

    def to_dict(self) -> dict[str, Any]:
        """The suite's table, defaults filled (what ``suite.json`` records)."""
        return copy.deepcopy(self.table)


def _strings(value: Any):
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for v in value.values():
            yield from _strings(v)
    elif isinstance(value, list):
        for v in value:
            yield from _strings(v)


def referenced(methods: list[MethodSpec]) -> list[str]:
    """The ``[train]`` names the methods use (``{train.NAME}``), in order of first use."""
    found: list[str] = []
    for m in methods:
        for text in _strings([m.params, m.grid, m.optional_params]):
            for name in REF.findall(text):
                if name not in found:
                    found.append(name)
    return found


@dataclass(frozen=True)
class CellData:
    """The data a cell reads: its suite's ``[dataset]`` with the root resolved and one pose source."""

    format: str
    sequences: list[str]
    frames: Any
    root: str
    options: dict[str, Any] = field(default_factory=dict)
    poses: str | None = None  # None: the format's own (and the key absent from the config)

    def frames_of(self, sequence: str) -> Any:
        return frames_of(self.frames, sequence)

    def to_dict(self) -> dict[str, Any]:
        data = {"format": self.format, "sequences": self.sequences, "frames": self.frames, "root": self.root,
                "options": self.options, **({"poses": self.poses} if self.poses is not None else {})}
        return copy.deepcopy(data)


@dataclass(frozen=True)
class Cell:
    """One method with one parameter set over all the suite's sequences: what a backend runs.

    ``params`` are the method's keyword arguments (``{train.NAME}`` and ``{out}`` substituted),
    ``models`` what each ``[train.NAME]`` model it uses was found as
    (:meth:`~mos4d_bench.suites.models.ModelStatus.record`), ``fingerprint`` the digest of the code
    and inputs its numbers depend on (:func:`~mos4d_bench.suites.identity.cell_fingerprint`).
    """

    id: str
    dir: str
    method: str
    params: dict[str, Any]
    dataset: CellData
    evaluation: Evaluation
    seed: int
    export_predictions: bool
    suite_name: str
    suite_version: int
    fingerprint: dict[str, Any] = field(default_factory=dict)
    role: str | None = None
    models: dict[str, dict[str, Any]] = field(default_factory=dict)
    submission_zip: bool = False
    maps: MapSpec | None = None

    @property
    def folder(self) -> Path:
        """Where the cell writes (``dir``)."""
        return Path(self.dir)

    @property
    def sequences(self) -> list[str]:
        return self.dataset.sequences

    @property
    def suite(self) -> dict[str, Any]:
        """Its suite's name and version, as its records name them."""
        return {"name": self.suite_name, "version": self.suite_version}

    def to_dict(self) -> dict[str, Any]:
        """The cell's config as recorded in its summaries and compared on resume (key order included)."""
        config: dict[str, Any] = {
            "id": self.id, "dir": self.dir, "method": self.method, "params": copy.deepcopy(self.params),
            "dataset": self.dataset.to_dict(), "evaluation": self.evaluation.to_dict(), "seed": self.seed,
            "export_predictions": self.export_predictions, "suite": self.suite}
        # Keys only cells that need them carry, so existing cells keep their configs (and resume).
        if self.role:
            config["role"] = self.role
        if self.models:
            config["models"] = copy.deepcopy(self.models)
        if self.submission_zip:
            config["submission_zip"] = True
        if self.maps is not None:
            config["maps"] = self.maps.to_dict()
        config["fingerprint"] = copy.deepcopy(self.fingerprint)
        return config
