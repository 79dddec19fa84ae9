"""Fingerprints of the code a result depends on: the sources a module imports, transitively.

A suite cell's numbers depend on its method's code, the reader's and the harness's (env,
scoring, runner), and nothing else of the repository. The fingerprint hashes exactly those
files, found by following their ``import`` statements through the project's own modules,
and hashes each file's syntax tree without docstrings, so comments, docstrings and
formatting do not make a result stale while any change to what runs does.

>>> a = code_fingerprint(["mos4d_bench.scoring.confusion"])
>>> "mos4d_bench.scoring.confusion" in a["modules"], a["modules"][0]
(True, 'mos4d_bench')
>>> len(a["sha256"])
64
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
from functools import cache
from pathlib import Path
from typing import Any

PROJECT = ("mos4d_bench",)
# Package roots whose folders are looked up once; below them a module's file is found by its
# name alone, so that fingerprinting never imports (and runs) the code it fingerprints.
ROOTS = ("mos4d_bench.methods", "mos4d_bench.baselines", "mos4d_bench")


@cache
def _root_folder(root: str) -> Path | None:
    spec = importlib.util.find_spec(root)
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(list(spec.submodule_search_locations)[0])


@cache
def _outside_origin(module: str) -> str | None:
    """The file of a module outside the project (a method an outside package registers)."""
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        return None
    return spec.origin if spec and spec.origin and spec.origin.endswith(".py") else None


@cache
def _origin(module: str) -> str | None:
    """The source file of a project module (``.../__init__.py`` for a package), or None."""
    if module.split(".")[0] not in PROJECT:
        return _outside_origin(module)
    for root in ROOTS:
        if module == root or module.startswith(root + "."):
            folder = _root_folder(root)
            if folder is None:
                return None
            rel = module[len(root):].lstrip(".").split(".") if module != root else []
            base = folder.joinpath(*rel) if rel else folder
            for candidate in (base / "__init__.py", base.with_suffix(".py") if rel else None):
                if candidate is not None and candidate.is_file():
                    return str(candidate)
            return None
    return None


def _tree(path: str) -> ast.Module:
    return ast.parse(Path(path).read_text(), filename=path)


def _strip_docstrings(tree: ast.AST) -> ast.AST:
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant) \
                    and isinstance(body[0].value.value, str):
                node.body = body[1:] or [ast.Pass()]
    return tree


def canonical(node: Any) -> str:
    """A syntax tree as text that every supported Python (3.10 on) writes alike: node types and their
    fields, leaving out the empty ones. ``ast.dump`` does not: 3.12 adds ``type_params=[]`` to every
    function and class, 3.13 leaves out empty fields, so its digest moved every fingerprint (and made
    every committed table stale) on another Python than the one the table was run with."""
    if isinstance(node, ast.AST):
        fields = [f"{name}={canonical(value)}" for name, value in ast.iter_fields(node)
                  if value is not None and value != []]
        return f"{type(node).__name__}({', '.join(fields)})"
    if isinstance(node, list):
        return "[" + ", ".join(canonical(item) for item in node) + "]"
    return repr(node)


@cache
def _file_digest(path: str, mtime_ns: int) -> str:
    return hashlib.sha256(canonical(_strip_docstrings(_tree(path))).encode()).hexdigest()


def _imports(module: str, path: str, own: tuple[str, ...] = PROJECT) -> set[str]:
    """Modules of the project (or of ``own`` top-level packages) that ``module`` imports.

    Imports at module level and inside functions both count.
    """
    package = module if path.endswith("__init__.py") else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(_tree(path)):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parts = parts[: len(parts) - node.level + 1]
                base = ".".join(parts + ([node.module] if node.module else []))
            names = [f"{base}.{alias.name}" for alias in node.names] + [base]
        else:
            continue
        for name in names:
            if name.split(".")[0] in own:
                while name and _origin(name) is None:
                    name = name.rpartition(".")[0]
                if name:
                    found.add(name)
    return found


def source_closure(roots: list[str], within: str | None = None) -> list[str]:
    """Every project module the roots import, transitively, with the packages they live in.

    A root outside the project (an outside package's method) is followed within its own
    top-level package and into the project, never into other installed packages. ``within``:
    only the modules of that package, followed through its own imports.
    """
    own = tuple(sorted(set(PROJECT) | {r.split(".")[0] for r in roots}))
    seen: set[str] = set()
    todo = list(roots)
    while todo:
        name = todo.pop()
        if name in seen or _origin(name) is None or (within and not _inside(name, within)):
            continue
        seen.add(name)
        parent = name.rpartition(".")[0]
        if parent:
            todo.append(parent)  # importing a.b.c runs a and a.b first
        todo.extend(_imports(name, _origin(name), own))
    return sorted(seen)


def _inside(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def code_fingerprint(roots: list[str], within: str | None = None) -> dict[str, Any]:
    """``{"sha256", "modules"}``: the hash over the sources of :func:`source_closure`.

    Docstrings and comments are excluded. ``within``: only the modules of that package that the roots
    reach through it (e.g. the ``mos4d_bench.maps`` part of a map evaluation, whose other imports a cell's
    code part covers).
    """
    modules = source_closure(roots, within)
    digest = hashlib.sha256()
    for name in modules:
        path = _origin(name)
        digest.update(name.encode())
        digest.update(_file_digest(path, Path(path).stat().st_mtime_ns).encode())
    return {"sha256": digest.hexdigest(), "modules": modules}
