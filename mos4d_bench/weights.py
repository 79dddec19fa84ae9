"""Weights files a user passes are data, never code: a safe checkpoint reader, its hash, and
the settings that weights carry.

:func:`load_checkpoint_file` first tries ``torch.load(weights_only=True)``. What that refuses
(a PyTorch-Lightning checkpoint pickles e.g. ``pytorch_lightning.utilities.parsing.AttributeDict``
into its ``hyper_parameters``) is read again by :class:`RestrictedUnpickler`: it hands out
only the globals torch's own weights-only unpickler allows (tensor rebuild functions, storage
types, dtypes, ``OrderedDict``, ...) and turns every other class the file names into a
:class:`ForeignObject`, an inert ``dict`` that keeps the constructor arguments and state it
is given. It never imports a module and never calls anything from the file, so neither
pytorch-lightning nor MinkowskiEngine is needed (nor run).

:func:`resolve_settings` merges a method's defaults, the settings stored with its weights
and the user's parameters, and says where each value came from.
"""

from __future__ import annotations

import _compat_pickle
import math
import pickle
import types
from collections import OrderedDict
from collections.abc import Mapping
from pathlib import Path
from typing import Any

SOURCES = ("user", "weights", "default")


class WeightsError(ValueError):
    """A weights file that cannot be used; the message is one line naming the file."""


class WeightsNotFoundError(WeightsError, FileNotFoundError):
    """A weights file that does not exist."""


def shipped_names(folder: Path, pattern: str = "*.pt") -> list[str]:
    """The models shipped in ``folder``, what ``weights=NAME`` accepts: the model zoo's layout is one folder per
    model, ``FOLDER/NAME/NAME.pt`` (with its card and curves), or ``FOLDER/NAME/`` itself when the model is a
    folder (a SalsaNext-style release folder); ``pattern`` matches the file, or the folder."""
    folder = Path(folder)
    files = [p.name for p in folder.glob(f"*/{pattern}") if p.is_file() and p.stem == p.parent.name]
    folders = [p.name for p in folder.glob(pattern) if p.is_dir() and not (p / f"{p.name}.pt").is_file()]
    return sorted(files + folders)


def zoo_path(folder: Path, name: str, suffixes: tuple[str, ...] = (".pt",)) -> Path | None:
    """The model ``name`` (a file name, or its stem) shipped in ``folder``'s zoo, or None."""
    stem = next((name[:-len(s)] for s in suffixes if name.endswith(s)), name)
    for candidate in (folder / stem / name, *(folder / stem / f"{stem}{s}" for s in suffixes), folder / name):
        if candidate.exists():
            return candidate
    return None


def shipped_weights(name: str | Path, folder: Path, suffixes: tuple[str, ...] = (".pt",)) -> str:
    """``weights=NAME``: the path as given when it exists or names a folder; else the model shipped in
    ``folder`` by its file name or stem (``mos4d_urban_long``, ``mos4d_urban_long.pt``), else as given (the
    reader then says it is missing)."""
    path = Path(str(name)).expanduser()
    if path.exists() or len(path.parts) != 1:
        return str(name)
    found = zoo_path(Path(folder), path.name, suffixes)
    return str(found) if found is not None else str(name)


# ------------------------------------------------------------------ the restricted reader


class ForeignObject(dict):
    """An inert stand-in for a class a checkpoint names but this project does not import.

    Items a pickle sets (``SETITEMS``, a ``dict`` subclass such as Lightning's ``AttributeDict``)
    stay items; the state of a plain object (``BUILD``) is merged in as items; constructor
    arguments go to ``"__args__"`` and appended items (a ``list`` subclass) to ``"__items__"``.
    ``__foreign__`` names the class it replaces.
    """

    __foreign__ = "?"

    def __new__(cls, *args: Any, **kwargs: Any) -> ForeignObject:
        obj = super().__new__(cls)
        if args:
            dict.__setitem__(obj, "__args__", list(args))
        return obj

    def __init__(self, *args: Any, **kwargs: Any) -> None:  # dict's would read args as items
        if kwargs:
            self.update(kwargs)

    def __setstate__(self, state: Any) -> None:
        if isinstance(state, tuple) and len(state) == 2 and (state[0] is None or isinstance(state[0], dict)):
            state = {**(state[0] or {}), **(state[1] or {})}  # (__dict__, slots)
        if isinstance(state, dict):
            self.update(state)
        elif state is not None:
            self["__state__"] = state

    def append(self, item: Any) -> None:
        self.setdefault("__items__", []).append(item)

    def extend(self, items: Any) -> None:
        self.setdefault("__items__", []).extend(items)

    def __reduce_ex__(self, protocol: int):  # saved as an OrderedDict of its items (weights_only can read that)
        return (OrderedDict, (), None, None, iter(self.items()))


def _torch_allowed_globals() -> dict[str, Any]:
    """``module.name`` -> object: the globals torch's weights-only unpickler itself allows."""
    from torch import _weights_only_unpickler

    return dict(_weights_only_unpickler._get_allowed_globals())


class RestrictedUnpickler(pickle._Unpickler):
    """An unpickler whose ``find_class`` never imports: torch's allowlist, else a stand-in.

    ``BUILD`` (setting an object's state) is restricted as in torch's weights-only unpickler:
    only stand-ins, tensors, parameters and ``OrderedDict``s take a state, so a file cannot set
    attributes on the classes it names. This is pickle's pure-Python unpickler, whose opcode
    table can be restricted; checkpoints are small pickles around tensor storages.
    ``foreign`` collects the full names of the classes replaced by :class:`ForeignObject`.
    """

    _allowed: dict[str, Any] | None = None
    dispatch = dict(pickle._Unpickler.dispatch)

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.foreign: set[str] = set()

    def find_class(self, module: str, name: str) -> Any:
        if RestrictedUnpickler._allowed is None:
            RestrictedUnpickler._allowed = _torch_allowed_globals()
        # Python 2 names of protocol-2 pickles (``__builtin__.set``), renamed as pickle itself does.
        if (module, name) in _compat_pickle.NAME_MAPPING:
            module, name = _compat_pickle.NAME_MAPPING[(module, name)]
        elif module in _compat_pickle.IMPORT_MAPPING:
            module = _compat_pickle.IMPORT_MAPPING[module]
        full = f"{module}.{name}"
        if full in RestrictedUnpickler._allowed:
            return RestrictedUnpickler._allowed[full]
        self.foreign.add(full)
        return type(name, (ForeignObject,), {"__module__": "mos4d_bench.weights.foreign", "__foreign__": full})

    def load_build(self) -> None:
        import torch

        state = self.stack.pop()
        inst = self.stack[-1]
        if isinstance(inst, ForeignObject) or type(inst) is torch.nn.Parameter:
            inst.__setstate__(state)
        elif type(inst) is torch.Tensor:
            inst.set_(*state)  # legacy tensors
        elif type(inst) is OrderedDict:
            inst.__dict__.update(state)
        else:
            raise pickle.UnpicklingError(f"refusing to set the state of a {type(inst).__name__}")

    dispatch[pickle.BUILD[0]] = load_build


def _restricted_pickle_module(foreign: set[str]) -> types.ModuleType:
    """A ``pickle``-like module for ``torch.load(pickle_module=...)`` offering only the restricted
    unpickler; the names of replaced classes are added to ``foreign``."""

    class Unpickler(RestrictedUnpickler):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self.foreign = foreign

    module = types.ModuleType("mos4d_bench_restricted_pickle")
    module.Unpickler = Unpickler
    module.load = lambda file, **kwargs: Unpickler(file, **kwargs).load()
    return module


def load_checkpoint_file(path: str | Path) -> tuple[Any, list[str]]:
    """Read a ``torch.save`` file without running code from it.

    Returns:
        The loaded object (tensors on the CPU) and the sorted names of the classes that
        were replaced by inert :class:`ForeignObject` stand-ins (empty when
        ``weights_only=True`` alone could read it).

    Raises:
        WeightsNotFoundError: no such file.
        WeightsError: the file is not a PyTorch checkpoint.
    """
    import torch

    path = Path(path)
    if not path.is_file():
        raise WeightsNotFoundError(f"weights file {path} not found")
    with open(path, "rb") as f:
        head = f.read(4)
    if head[:4] != b"PK\x03\x04" and head[:1] != b"\x80":  # torch.save writes a zip archive (or, before 1.6, a pickle)
        raise WeightsError(f"{path}: not a PyTorch checkpoint (neither a torch.save zip archive nor a pickle)")
    try:
        return torch.load(path, map_location="cpu", weights_only=True), []
    except pickle.UnpicklingError:
        pass  # refused or unreadable: the restricted reader decides which
    except Exception as exc:
        raise WeightsError(f"{path}: not a PyTorch checkpoint ({type(exc).__name__}: {_one_line(exc)})") from None
    foreign: set[str] = set()
    try:
        # Safe although torch treats an explicit pickle_module as "not weights_only": this
        # unpickler only ever returns torch's weights-only allowlist or inert stand-ins.
        obj = torch.load(path, map_location="cpu", pickle_module=_restricted_pickle_module(foreign))
    except Exception as exc:
        raise WeightsError(f"{path}: not a PyTorch checkpoint ({type(exc).__name__}: {_one_line(exc)})") from None
    return obj, sorted(foreign)


def _one_line(exc: BaseException, limit: int = 160) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def plain(obj: Any) -> Any:
    """Stand-ins, ``OrderedDict``s and other mappings as plain dicts, recursively (tensors stay)."""
    if isinstance(obj, Mapping):
        return {k: plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    return obj


def find_mapping(obj: Any, keys: tuple[str, ...], depth: int = 3) -> Mapping | None:
    """The first mapping (breadth-first, up to ``depth`` levels) that holds any of ``keys``."""
    level = [obj]
    for _ in range(depth + 1):
        nxt = []
        for item in level:
            if isinstance(item, Mapping):
                if any(k in item for k in keys):
                    return item
                nxt.extend(v for v in item.values() if isinstance(v, Mapping))
        level = nxt
    return None


# ------------------------------------------------------------------ settings and their sources


def same_value(a: Any, b: Any) -> bool:
    """Equal, with numbers compared to 1e-6 (0.1 from YAML and 0.1 as float32 agree)."""
    if isinstance(a, bool) or isinstance(b, bool):
        return bool(a) == bool(b) and type(a) is type(b)
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(float(a), float(b), rel_tol=1e-6, abs_tol=1e-9)
    return a == b


def resolve_settings(defaults: Mapping[str, Any], user: Mapping[str, Any], stored: Mapping[str, Any], *,
                     binding: tuple[str, ...] = (), strict: bool = True, file: str = "weights"
                     ) -> tuple[dict[str, Any], dict[str, str]]:
    """Each setting's value and source: the user's (``user``), the weights' (``weights``) or the default.

    A user value for a ``binding`` setting (one the network was trained with, e.g. the voxel
    size) that contradicts the stored one is an error naming both, unless ``strict`` is False.

    >>> resolve_settings({"n_scans": 10, "prior": 0.25}, {"prior": 0.5}, {"n_scans": 5})
    ({'n_scans': 5, 'prior': 0.5}, {'n_scans': 'weights', 'prior': 'user'})
    """
    values: dict[str, Any] = {}
    sources: dict[str, str] = {}
    for key, default in defaults.items():
        given = user.get(key)
        if given is not None:
            if strict and key in binding and stored.get(key) is not None and not same_value(given, stored[key]):
                raise WeightsError(f"{key}={given} contradicts {file}, which was trained with {key}={stored[key]} "
                                   f"(pass strict=false to run it anyway)")
            values[key], sources[key] = given, "user"
        elif stored.get(key) is not None:
            values[key], sources[key] = stored[key], "weights"
        else:
            values[key], sources[key] = default, "default"
    return values, sources
