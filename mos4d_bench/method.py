"""The step API every MOS method implements, and the method registry.

A method sees one observation per scan (points in the sensor frame, pose, timestamp,
scan index; never labels) and returns a :class:`~mos4d_bench.types.StepOutput`: moving
scores for the current scan plus optional revisions of earlier scans still inside its
``horizon``. The runner owns the loop and the clock; methods never time themselves.

Adding a method: a module under ``baselines/`` or a package under ``methods/`` with a
:class:`Method` subclass, and one line in :data:`METHODS`. Outside packages register
``NAME = "module:Class"`` in the entry-point group ``mos4d_bench.methods``. A learned
method names its trainer as a class attribute (``trainer = "module:function"``), which
``mos4d-bench train NAME`` runs.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mos4d_bench.registry import lookup, with_entry_points
from mos4d_bench.types import StepOutput

ENTRY_POINT_GROUP = "mos4d_bench.methods"

# name -> "module:Class"; imported only when used.
METHODS: dict[str, str] = {
    "mos4d": "mos4d_bench.methods.mos4d.method:Mos4dMethod",
    "static": "mos4d_bench.baselines.trivial:StaticMethod",
    "random": "mos4d_bench.baselines.trivial:RandomMethod",
    "oracle": "mos4d_bench.baselines.oracle:OracleMethod",
    "sceneflow": "mos4d_bench.baselines.sceneflow:SceneFlowMethod",
    "movable": "mos4d_bench.baselines.movable:MovableMethod",
    "lmnet": "mos4d_bench.baselines.lmnet.method:LMNetMethod",
    "predictions": "mos4d_bench.baselines.predictions:PredictionsMethod",
    "semantic-movable": "mos4d_bench.baselines.semantic_movable:SemanticMovableMethod",
}


@dataclass
class SequenceInfo:
    """What a method may know about a sequence before its first scan."""

    name: str
    n_scans: int
    scan_period: float
    has_poses: bool
    sensor: str | None = None
    provenance: dict[str, Any] = field(default_factory=dict)


class Method:
    """Base class of MOS methods.

    Attributes:
        name: the registry name.
        horizon: how many scans back a method may still revise (0: online only).
        oracle: True for methods that read ground truth; every table marks them.
        needs_poses: the runner refuses sequences without poses for such methods.
        device: ``"cpu"`` or a torch device string; the runner synchronises CUDA when timing.
        trainer: ``"module:function"`` of the method's trainer (``train(TrainConfig) -> card``),
            or None for methods without weights to learn.
        deterministic: True when two runs with the same seed give the same scores (the runner
            seeds Python, NumPy and torch before ``reset``); ``check_method`` fails a method that
            says so and is not. A method that cannot repeat itself (unseeded entropy, CUDA atomics)
            sets it False, on the class or the instance.
        timed: False for methods whose step does not compute the labels (replayed imported
            predictions): the runner does not time them, and their latency is reported as not measured.
        imported: True for methods that replay labels computed outside the harness; tables mark them.
        context: how many scans before a scan its scores (and its later revisions) depend on; None when
            they may depend on every scan since ``reset`` (a generator drawn on from the start, a map).
            A replay started ``context`` scans early then gives what a replay from the sequence's start
            gives (:meth:`replay_from`), which lets a cell be revalidated on a few scans
            (:mod:`mos4d_bench.suites.revalidate`); tests hold every method to what it declares.
    """

    name: str = "method"
    horizon: int = 0
    oracle: bool = False
    needs_poses: bool = False
    device: str = "cpu"
    trainer: str | None = None
    deterministic: bool = True
    timed: bool = True
    imported: bool = False
    context: int | None = None

    def replay_from(self, position: int) -> int:
        """The latest position from which a replay (a fresh ``reset``, then every scan in order) gives the
        scores and revisions of the scan at ``position``, and of every later one, exactly as a replay from
        the sequence's start does. 0 when the method does not declare its :attr:`context`."""
        return 0 if self.context is None else max(0, position - int(self.context))

    @classmethod
    def shipped(cls) -> list[str]:
        """The models shipped with the package that ``weights=NAME`` takes by name (none for most methods)."""
        return []

    def params(self) -> dict[str, Any]:
        """The parameters that define this instance (recorded with every result)."""
        return {}

    def param_sources(self) -> dict[str, str]:
        """Where each parameter came from (``user``, ``weights``, ``default``, ...); {} when the method does not say."""
        return {}

    def reset(self, info: SequenceInfo) -> None:
        """Start a new sequence."""

    def step(self, observation: dict[str, Any]) -> StepOutput:
        raise NotImplementedError

    def flush(self) -> dict[int, np.ndarray]:
        """Last revisions at the end of the sequence, keyed by scan index."""
        return {}

    def see_truth(self, labels: np.ndarray | None, semantic: np.ndarray | None) -> None:
        """Oracles only: the runner hands over the current scan's ground truth before ``step``."""


def parse_value(text: str) -> Any:
    """``"3"`` -> 3, ``"0.5"`` -> 0.5, ``"true"`` -> True, anything else stays a string."""
    low = text.strip().lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    if low in ("none", "null"):
        return None
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text.strip()


def parse_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """Split ``"NAME:k=v,k2=v2"`` into the name and typed keyword arguments.

    >>> parse_spec("random:p=0.1,seed=3")
    ('random', {'p': 0.1, 'seed': 3})
    """
    name, _, rest = spec.partition(":")
    params: dict[str, Any] = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"method parameter {item!r} in {spec!r} is not key=value")
        params[key.strip()] = parse_value(value)
    return name.strip(), params


def available_methods() -> dict[str, str]:
    """The project's methods plus those outside packages register as entry points."""
    return with_entry_points(METHODS, ENTRY_POINT_GROUP)


def method_class(name: str) -> type[Method]:
    return lookup(available_methods(), name, "method")


_KINDS = {"bool": bool, "int": int, "float": float}


def check_params(name: str, cls: type, params: dict[str, Any]) -> None:
    """Unknown parameter names (listing the valid ones) and values of the wrong kind (naming the parameter).

    >>> check_params("random", method_class("random"), {"q": 0.1})
    Traceback (most recent call last):
    ...
    ValueError: method 'random' has no parameter 'q'; its parameters: p, seed
    """
    signature = inspect.signature(cls)
    accepted = {k: p for k, p in signature.parameters.items() if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}
    open_ended = any(p.kind is p.VAR_KEYWORD for p in signature.parameters.values())
    for key, value in params.items():
        if key not in accepted:
            if open_ended:
                continue
            raise ValueError(f"method {name!r} has no parameter {key!r}; its parameters: "
                             f"{', '.join(accepted) or 'none'}")
        param = accepted[key]
        # The kinds a parameter takes, from its annotation ("int | None") or its default's type.
        text = param.annotation if isinstance(param.annotation, str) else getattr(param.annotation, "__name__", "")
        kinds = {k for k in _KINDS if k in str(text).replace("|", " ").split()}
        if not kinds and param.default is not inspect.Parameter.empty and param.default is not None:
            kinds = {k for k, t in _KINDS.items() if type(param.default) is t}
        if not kinds or value is None or "str" in str(text).split():
            continue
        numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
        ok = (isinstance(value, bool) and "bool" in kinds) or (numeric and kinds & {"int", "float"}) \
            or (isinstance(value, bool) and kinds & {"int"})
        if not ok:
            raise ValueError(f"method {name!r}: parameter {key}={value!r} must be {' or '.join(sorted(kinds))}")


def make_method(spec: str | Method, **overrides: Any) -> Method:
    """Build a method from ``"NAME:k=v,..."`` (CLI) or a name plus keyword arguments (suites)."""
    if isinstance(spec, Method):
        return spec
    name, params = parse_spec(spec)
    params.update(overrides)
    cls = method_class(name)
    check_params(name, cls, params)
    try:
        return cls(**params)
    except TypeError as exc:
        raise ValueError(f"method {name!r}: bad parameters {params} ({exc})") from None
