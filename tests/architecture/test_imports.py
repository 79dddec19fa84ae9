"""The plan of the house: no import cycles, and data flowing one way through the layers.

Every import counts, the ones inside functions too, so a cycle cannot hide behind a
function-level import. Layers, lowest first: what every layer uses; readers, simulator,
sparse engine and pictures; scoring; results; the step API and the env's spaces; the env and
training utilities; the methods; the runner; suites; reports; the command line.
"""

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
ROOTS = {"mos4d_bench": REPO / "mos4d_bench", "mos4d_bench.methods": REPO / "methods",
         "mos4d_bench.baselines": REPO / "baselines", "tests": REPO / "tests"}

LAYERS = [
    ["mos4d_bench", "mos4d_bench.types", "mos4d_bench.registry", "mos4d_bench.seeding", "mos4d_bench.provenance",
     "mos4d_bench.labels",
     "mos4d_bench.fingerprint", "mos4d_bench.progress"],
    ["mos4d_bench.datasets", "mos4d_bench.sim", "mos4d_bench.sparse", "mos4d_bench.viz"],
    ["mos4d_bench.scoring", "mos4d_bench.realism"],
    ["mos4d_bench.results", "mos4d_bench.run_census"],
    ["mos4d_bench.method", "mos4d_bench.spaces"],
    ["mos4d_bench.env", "mos4d_bench.training", "mos4d_bench.weights"],
    ["mos4d_bench.methods", "mos4d_bench.baselines"],
    ["mos4d_bench.runner", "mos4d_bench.testing", "mos4d_bench.checks", "mos4d_bench.maps"],
    ["trainers"],  # a method's trainer (methods/NAME/train.py) may run the method through the loop
    ["mos4d_bench.suites"],
    ["mos4d_bench.report"],
    ["mos4d_bench.cli", "mos4d_bench.__main__"],
    ["tests"],
]


def modules() -> dict[str, Path]:
    found = {}
    for prefix, folder in ROOTS.items():
        for path in folder.rglob("*.py"):
            rel = path.relative_to(folder).with_suffix("").parts
            if rel[-1] == "__init__":
                rel = rel[:-1]
            if prefix == "mos4d_bench" and rel and rel[0] in ("methods", "baselines"):
                continue
            found[".".join((prefix, *rel))] = path
    return found


def import_graph() -> dict[str, dict[str, int]]:
    """module -> {imported project module: line}, from every import statement in the module."""
    mods = modules()
    graph: dict[str, dict[str, int]] = {}
    for name, path in mods.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        edges: dict[str, int] = {}
        tree = ast.parse(path.read_text())
        # Imports only type checkers see (`if TYPE_CHECKING:`) count too: a circle through them is still a
        # circle in the design, and the layers forbid them as they forbid any import.
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(parts + ([node.module] if node.module else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            else:
                continue
            for target in targets:
                while target and target not in mods:
                    target = target.rpartition(".")[0]
                if target and target != name:
                    edges.setdefault(target, node.lineno)
        graph[name] = edges
    return graph


def layer_of(name: str) -> int:
    if name.startswith(("mos4d_bench.methods.", "mos4d_bench.baselines.")) and name.endswith(".train"):
        return LAYERS.index(["trainers"])
    best, level = -1, None
    for i, names in enumerate(LAYERS):
        for prefix in names:
            # The package itself is listed alone: a new subpackage must be given its layer here.
            below = name.startswith(prefix + ".") and prefix != "mos4d_bench"
            if (name == prefix or below) and len(prefix) > best:
                best, level = len(prefix), i
    assert level is not None, f"{name} belongs to no layer: add it to LAYERS"
    return level


def test_no_import_cycles():
    graph = import_graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"


def test_imports_only_go_down_the_layers():
    upward = []
    for name, edges in import_graph().items():
        for target, line in edges.items():
            if layer_of(target) > layer_of(name):
                upward.append(f"{name}:{line} imports {target}")
    assert not upward, "imports against the data flow:\n" + "\n".join(sorted(upward))


def test_modules_stay_small():
    """No module outside the simulator over ~300 lines (STYLE.md: split before they grow)."""
    big = [f"{p.relative_to(REPO)} ({n} lines)" for p in [*modules().values(), *(REPO / "benchmarks").glob("*.py")]
           if "sim" not in p.relative_to(REPO).parts and (n := len(p.read_text().splitlines())) > 320]
    assert not big, f"modules over 320 lines: {big}"


def _home(module: str) -> str:
    """The package a module belongs to: ``mos4d_bench.sim``, ``mos4d_bench.baselines.lmnet``, ..."""
    parts = module.split(".")
    return ".".join(parts[:3 if parts[1:2] in (["methods"], ["baselines"]) else 2])


def test_no_private_names_cross_packages():
    """A ``_name`` is its package's own: another package importing it couples to what may change unannounced."""
    crossing = []
    for name, path in modules().items():
        if not name.startswith("mos4d_bench."):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("mos4d_bench."):
                private = [a.name for a in node.names if a.name.startswith("_") and not a.name.startswith("__")]
                if private and _home(node.module) != _home(name):
                    crossing.append(f"{name} imports {', '.join(private)} from {node.module}")
    assert not crossing, crossing
