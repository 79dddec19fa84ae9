"""Copies of leaderboard tables in another Markdown file (the README), refreshed from their source.

A copy is a table whose paragraph before it names its source: ``copied from
[leaderboard/X.md](leaderboard/X.md)`` or ``(from [X](leaderboard/X.md))``. Refreshing
replaces the copy's rows (and header) with the source's table of the same header (or the
source's only table), its relative links rewritten for the copy's folder; the text around it is
kept. ``tests/test_readme.py`` checks the same pairing, so a refreshed README passes it. Copies
may live in several files (the README and pages in ``docs/``): :func:`sync_pages` refreshes them
all, each copy's links rewritten for its own file's folder (``../leaderboard/X.md`` from ``docs/``).

>>> row = "| x | [t](t.md) | [w](http://a/b.md) |"
>>> _relink(row, Path("leaderboard"), Path("."))
'| x | [t](leaderboard/t.md) | [w](http://a/b.md) |'
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from pathlib import Path

LINK = re.compile(r"\[([^\]]*)\]\(([^)\s]+)\)")
SOURCE = re.compile(r"\bfrom\s+\[[^\]]*\]\(([^)\s#]+\.md)\)")
RULE = re.compile(r"\|?\s*:?-+:?\s*(\|\s*:?-+:?\s*)*\|?")


class ReadmeError(ValueError):
    """A copy whose source is missing or has no matching table."""


def _is_table(lines: list[str], i: int) -> bool:
    return lines[i].lstrip().startswith("|") and i + 1 < len(lines) and bool(RULE.fullmatch(lines[i + 1].strip()))


def _tables(lines: list[str]) -> list[tuple[int, int, str]]:
    """(first line, end line exclusive, paragraph before) of every table."""
    found, i = [], 0
    while i < len(lines):
        if not _is_table(lines, i):
            i += 1
            continue
        k, para = i - 1, []
        while k >= 0 and not lines[k].strip():
            k -= 1
        while k >= 0 and lines[k].strip() and not lines[k].lstrip().startswith(("|", "#", "```")):
            para.insert(0, lines[k])
            k -= 1
        end = i + 2
        while end < len(lines) and lines[end].lstrip().startswith("|"):
            end += 1
        found.append((i, end, " ".join(para)))
        i = end
    return found


def _relink(line: str, source_dir: Path, copy_dir: Path) -> str:
    def move(m: re.Match) -> str:
        target, sep, anchor = m.group(2).partition("#")
        if not target or re.match(r"^[a-z]+:", target) or target.startswith("/"):
            return m.group(0)
        moved = os.path.relpath(source_dir / target, copy_dir)
        return f"[{m.group(1)}]({Path(moved).as_posix()}{sep}{anchor})"

    return LINK.sub(move, line)


def _refreshed(readme: Path, out: Path) -> tuple[list[str], list[str]]:
    """``readme``'s lines with its copies of tables in ``out`` refreshed, and the sources of those that changed."""
    try:
        lines = readme.read_text().splitlines()
    except OSError as exc:
        raise ReadmeError(f"{readme}: cannot read ({exc.strerror or exc})") from None
    changed: list[str] = []
    for start, end, before in reversed(_tables(lines)):
        found = SOURCE.search(before)
        if found is None:
            continue
        source = (readme.parent / found.group(1)).resolve()
        if source.parent != out:
            continue  # a copy of something else than this leaderboard
        if not source.is_file():
            raise ReadmeError(f"{readme} line {start + 1}: copied from {found.group(1)}, which does not exist")
        src_lines = source.read_text().splitlines()
        candidates = [(a, b) for a, b, _ in _tables(src_lines) if src_lines[a].strip() == lines[start].strip()]
        if not candidates:
            whole = _tables(src_lines)
            if len(whole) != 1:
                raise ReadmeError(f"{readme} line {start + 1}: no table in {found.group(1)} has the header "
                                  f"{lines[start].strip()}")
            candidates = [(whole[0][0], whole[0][1])]
        a, b = candidates[0]
        fresh = [_relink(line, source.parent, readme.parent.resolve()) for line in src_lines[a:b]]
        if fresh != lines[start:end]:
            lines[start:end] = fresh
            changed.append(found.group(1))
    return lines, changed[::-1]


def sync_copies(readme: str | Path, out: str | Path) -> list[str]:
    """Refresh ``readme``'s tables copied from files in ``out``; returns the sources of the copies that changed."""
    readme = Path(readme)
    lines, changed = _refreshed(readme, Path(out).resolve())
    if changed:
        readme.write_text("\n".join(lines) + "\n")
    return changed


def pages(readme: str | Path | Iterable[str | Path] | None) -> list[Path]:
    """The files ``--readme`` names: none, one, or several (each once, in the order given).

    >>> pages(None), pages("README.md"), pages(["README.md", "docs/a.md", "README.md"])
    ([], [PosixPath('README.md')], [PosixPath('README.md'), PosixPath('docs/a.md')])
    """
    if readme is None:
        return []
    given = [Path(readme)] if isinstance(readme, (str, os.PathLike)) else [Path(p) for p in readme]
    unique: dict[Path, Path] = {}
    for page in given:
        unique.setdefault(page.resolve(), page)
    return list(unique.values())


def sync_pages(readme: str | Path | Iterable[str | Path] | None, out: str | Path) -> list[Path]:
    """Refresh the copies in every file of ``readme`` (see :func:`pages`); returns the files rewritten.

    Every file is read and checked before any is written, so a copy with a missing source in one
    file leaves all of them as they were.
    """
    out = Path(out).resolve()
    refreshed = [(page, *_refreshed(page, out)) for page in pages(readme)]
    for page, lines, changed in refreshed:
        if changed:
            page.write_text("\n".join(lines) + "\n")
    return [page for page, _, changed in refreshed if changed]
