"""The model zoo's manifest, ``docs/models.md``: what each shipped model is for, and what re-makes each retired one.

A shipped model is a folder of its own under a method's weights folder (``WEIGHTS_DIR/NAME/``: the
weights, ``model_card.md`` / ``.json``, ``curves.csv`` / ``.png``; see
:mod:`mos4d_bench.training.ship`). Everything the manifest says of it is read, not typed: its method
and its ``[train.*]`` entry (the models files under ``suites/common/``, whose ``shipped`` names it;
the entry's ``init`` is what it was trained from), whether it is a method's default (the method
module's ``DEFAULT_WEIGHTS``), and which committed tables use it (their rows' parameters). Only the
retired models are listed by hand, in ``suites/common/zoo.toml``: out of the tree, each with the
entry whose command re-makes it and a commit that still holds its bytes.

    python -m mos4d_bench.report.zoo [--check]     # write docs/models.md (--check: exit 1 if it differs)
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

REPO = Path(__file__).resolve().parents[2]
MANIFEST = REPO / "docs" / "models.md"
RETIRED = REPO / "suites" / "common" / "zoo.toml"
WEIGHTS_DIRS = {"mos4d": REPO / "methods" / "mos4d" / "weights", "mapmos": REPO / "methods" / "mapmos" / "weights",
                "lmnet": REPO / "baselines" / "weights", "semantic-movable": REPO / "baselines" / "weights"}
LIMIT_MB = 60.0  # issue 31: the tracked weights at most 60 MB


@dataclass(frozen=True)
class Shipped:
    name: str  # the folder's name, what weights=NAME accepts
    folder: Path
    entry: str | None  # the [train.*] entry whose `shipped` names it
    entry_file: str | None
    method: str | None
    init: str | None
    description: str

    @property
    def megabytes(self) -> float:
        return sum(p.stat().st_size for p in self.folder.rglob("*") if p.is_file()) / 1e6


def train_entries() -> dict[str, tuple[str, dict]]:
    """Every ``[train.NAME]`` of the models files: NAME -> (file, section)."""
    found: dict[str, tuple[str, dict]] = {}
    for path in sorted((REPO / "suites" / "common").glob("models-*.toml")):
        for name, section in (tomllib.loads(path.read_text()).get("train") or {}).items():
            found[name] = (path.relative_to(REPO).as_posix(), section)
    return found


def _stem(shipped: str) -> str:
    return Path(str(shipped)).name.removesuffix(".pt")


def zoo_folders() -> list[Path]:
    """The shipped models' folders in the tree (a folder under a weights folder)."""
    folders = {p for d in set(WEIGHTS_DIRS.values()) if d.is_dir() for p in d.iterdir() if p.is_dir()}
    return sorted(folders, key=lambda p: p.name)


def shipped_models() -> list[Shipped]:
    entries = train_entries()
    by_stem = {_stem(s["shipped"]): (n, f, s) for n, (f, s) in entries.items() if s.get("shipped")}
    models = []
    for folder in zoo_folders():
        name, file, section = by_stem.get(folder.name, (None, None, {}))
        init = (section.get("params") or {}).get("init")
        models.append(Shipped(folder.name, folder, name, file, section.get("method"),
                              str(init) if init else None, str(section.get("description", ""))))
    return models


def defaults() -> dict[str, str]:
    """Folder name -> the method whose default it is."""
    from mos4d_bench.method import method_class

    found = {}
    for method in WEIGHTS_DIRS:
        try:
            module = sys.modules[method_class(method).__module__]
        except (ValueError, ImportError):
            continue
        default = getattr(module, "DEFAULT_WEIGHTS", None)
        if default is not None:
            path = Path(default)
            found[path.name if path.suffix != ".pt" else path.stem] = method
    return found


def tables_using(name: str) -> list[str]:
    """The committed tables (leaderboard/*.csv) a row of which ran with the model ``name``."""
    names = (f"{name}.pt", f"/{name}\"", f"/{name}'", f"\"{name}\"")
    return sorted(p.stem for p in (REPO / "leaderboard").glob("*.csv")
                  if any(n in p.read_text() for n in names))


def retired() -> dict[str, dict]:
    return dict((tomllib.loads(RETIRED.read_text()).get("retired") or {}) if RETIRED.is_file() else {})


def render() -> str:
    models, used_as_default, entries = shipped_models(), defaults(), train_entries()
    total = sum(m.megabytes for m in models)
    lines = ["# Model zoo", "",
             "Written by `python -m mos4d_bench.report.zoo` from the tree (`mos4d_bench/report/zoo.py` says how);",
             "edit `suites/common/zoo.toml` (retired models) or the models files, not this page. Every model's",
             "own figures (data, steps, validation, sittings, hardware) are in its folder's `model_card.md`.", "",
             f"## Shipped ({len(models)} models, {total:.1f} MB in the tree; at most {LIMIT_MB:.0f} MB)", "",
             "| model | method | MB | default of | tables that use it | trained from | made by |",
             "|---|---|---|---|---|---|---|"]
    for m in models:
        rel = m.folder.relative_to(REPO).as_posix()
        tables = ", ".join(f"[{t}](../leaderboard/{t}.md)" for t in tables_using(m.name)) or "none"
        made = f"`[train.{m.entry}]` in `{m.entry_file}`" if m.entry else "no models-file entry"
        lines.append(f"| [`{m.name}`](../{rel}/) | {m.method or '?'} | {m.megabytes:.1f} | "
                     f"{used_as_default.get(m.name, '')} | {tables} | {m.init or 'scratch'} | {made} |")
    lines += ["", "## Retired", "",
              "Out of the tree; git keeps their bytes (`git show COMMIT:PATH > FILE`), and the entry's command",
              "re-makes each (`mos4d-bench suite FILE --train-missing`, or the command its card quotes).", "",
              "| model | was | re-made by | in commit | why retired |", "|---|---|---|---|---|"]
    for name, r in sorted(retired().items()):
        entry = r.get("train")
        made = f"`[train.{entry}]` in `{entries[entry][0]}`" if entry in entries else "the sittings its card lists"
        lines.append(f"| `{name}` | `{r.get('path', '')}` | {made} | "
                     f"{r.get('commit', '')} | {r.get('why', '')} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 when docs/models.md is not what the tree gives")
    args = parser.parse_args(argv)
    text = render()
    if args.check:
        current = MANIFEST.read_text() if MANIFEST.is_file() else ""
        if current != text:
            print(f"{MANIFEST.relative_to(REPO)} is stale: run python -m mos4d_bench.report.zoo", file=sys.stderr)
            return 1
        return 0
    MANIFEST.write_text(text)
    print(f"wrote {MANIFEST.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
