"""CI proves the README: .ci/run must run the README's install and test commands exactly.

The README and the pages under ``docs/`` it leads to are checked alike: every table copied from
``leaderboard/`` equals its source, and every relative link (images included) resolves.
"""

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# The README, every page under docs/ and CONTRIBUTING.md: wherever a copy of a leaderboard table or a link lives.
PAGES = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md")), REPO / "CONTRIBUTING.md"]


def _block_after(heading: str, text: str) -> str:
    section = text.split(f"## {heading}\n", 1)[1]
    return re.search(r"```bash\n(.*?)```", section, re.S).group(1).strip()


def test_ci_runs_the_readme_commands():
    readme = (REPO / "README.md").read_text()
    ci_lines = [ln.strip() for ln in (REPO / ".ci" / "run").read_text().splitlines()]
    for heading in ("Install", "Test"):
        command = _block_after(heading, readme)
        assert command in ci_lines, f"README's {heading} command {command!r} is not run by .ci/run"


# ---------------------------------------------------------------- tables copied from leaderboard/

LINK = re.compile(r"\[([^\]]*)\]\(([^)\s]+)\)")
# "copied from [leaderboard/X.md](leaderboard/X.md)" or "(from [X](leaderboard/X.md))" in the paragraph before a
# table; from a page in docs/ the link climbs first: "(../leaderboard/X.md)".
SOURCE = re.compile(r"\bfrom\s+\[[^\]]*\]\(((?:\.\./)*leaderboard/[^)\s#]+\.md)\)")


def split_row(line: str) -> list[str]:
    """A Markdown table row's cells: split on pipes that are not escaped (``\\|``), outer pipes dropped."""
    cells, cell, i = [], "", 0
    body = line.strip()
    body = body[1:] if body.startswith("|") else body
    body = body[:-1] if body.endswith("|") and not body.endswith("\\|") else body
    while i < len(body):
        if body[i] == "\\" and i + 1 < len(body) and body[i + 1] == "|":
            cell, i = cell + "\\|", i + 2
            continue
        if body[i] == "|":
            cells.append(cell.strip())
            cell = ""
        else:
            cell += body[i]
        i += 1
    return cells + [cell.strip()]


def markdown_tables(path: Path) -> list[dict]:
    """Every table of a Markdown file: its line, the paragraph before it, header and rows, links resolved.

    A link's target is made absolute from the file's folder, so ``(leaderboard/x.md)`` in the
    README and ``(x.md)`` in ``leaderboard/README.md`` compare equal; the link text and every other
    character of a cell are compared as written (whitespace runs collapsed).
    """
    lines = path.read_text().splitlines()

    def normal(cell: str) -> str:
        def resolve(m: re.Match) -> str:
            target, _, anchor = m.group(2).partition("#")
            if re.match(r"^[a-z]+:", target) or not target:
                return m.group(0)
            return f"[{m.group(1)}]({(path.parent / target).resolve()}{'#' + anchor if anchor else ''})"

        return " ".join(LINK.sub(resolve, cell).split())

    tables, i = [], 0
    while i < len(lines):
        is_table = lines[i].lstrip().startswith("|") and i + 1 < len(lines) \
            and re.fullmatch(r"\|?\s*:?-+:?\s*(\|\s*:?-+:?\s*)*\|?", lines[i + 1].strip())
        if not is_table:
            i += 1
            continue
        start, para = i, []
        k = i - 1
        while k >= 0 and not lines[k].strip():
            k -= 1
        while k >= 0 and lines[k].strip() and not lines[k].lstrip().startswith(("|", "#", "```")):
            para.insert(0, lines[k])
            k -= 1
        rows = []
        i += 2
        while i < len(lines) and lines[i].lstrip().startswith("|"):
            rows.append([normal(c) for c in split_row(lines[i])])
            i += 1
        header = [normal(c) for c in split_row(lines[start])]
        tables.append({"line": start + 1, "before": " ".join(para), "header": header, "rows": rows})
    return tables


def test_markdown_tables_parse_escaped_pipes_and_resolve_links(tmp_path):
    (tmp_path / "sub").mkdir()
    doc = tmp_path / "sub" / "doc.md"
    doc.write_text("Intro, copied from [t](../t.md):\n\n| a | b |\n|---|:-:|\n| x \\| y | [t](../t.md#top) |\n\ntext\n")
    (table,) = markdown_tables(doc)
    assert table["header"] == ["a", "b"] and table["line"] == 3
    assert table["rows"] == [["x \\| y", f"[t]({tmp_path / 't.md'}#top)"]]
    assert SOURCE.search("copied from [x](leaderboard/x.md), where") and not SOURCE.search("see [x](leaderboard/x.md)")
    assert SOURCE.search("copied from [x](../leaderboard/x.md), where").group(1) == "../leaderboard/x.md"


def check_copies(page: Path) -> list[str]:
    """Assert every table of ``page`` copied from ``leaderboard/`` equals its source; returns the sources copied."""
    leaderboard = REPO / "leaderboard"
    sources = {p: markdown_tables(p) for p in sorted(leaderboard.glob("*.md"))}
    copied = []
    for table in markdown_tables(page):
        found = SOURCE.search(table["before"])
        where = f"{page.relative_to(REPO)} line {table['line']}"
        if found is None:
            # A table with a leaderboard table's header must say where it is copied from.
            same = [p.name for p, ts in sources.items() if any(t["header"] == table["header"] for t in ts)]
            assert not same, (f"{where} has the header of a table in {same} but names no source "
                              "('copied from [..](leaderboard/..)')")
            continue
        path = (page.parent / found.group(1)).resolve()
        assert path in sources, f"{where} is copied from {found.group(1)}, which does not exist"
        candidates = [t for t in sources[path] if t["header"] == table["header"]]
        assert candidates, f"{where}: no table in {found.group(1)} has the header {table['header']}"
        if not any(t["rows"] == table["rows"] for t in candidates):
            want = candidates[0]["rows"]
            assert len(table["rows"]) == len(want), \
                f"{where}: {len(table['rows'])} rows, {found.group(1)} line {candidates[0]['line']} has {len(want)}"
            for r, (got, exp) in enumerate(zip(table["rows"], want)):
                for c, (g, e) in enumerate(zip(got, exp)):
                    assert g == e, (f"{where}, row {r + 1}, column {table['header'][c]!r}: {g!r} but "
                                    f"{found.group(1)} says {e!r}")
                assert len(got) == len(exp), f"{where}, row {r + 1}: {len(got)} cells, {found.group(1)} has {len(exp)}"
        copied.append(path.name)
    return copied


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_tables_copied_from_leaderboard_equal_their_source(page):
    check_copies(page)


def test_readme_copies_table_one_and_the_claims():
    copied = check_copies(REPO / "README.md")
    assert {"synthetic-benchmark-large-v2.md", "claims.md"} <= set(copied), \
        f"README.md copies {copied}; expected Table I (synthetic-benchmark-large-v2.md) and the claims (claims.md)"


def test_copies_in_docs_use_links_that_climb_out_of_docs(tmp_path):
    """A copy in docs/ names its source as ../leaderboard/X.md and its links resolve from there, as the tool writes."""
    (tmp_path / "leaderboard").mkdir()
    (tmp_path / "docs").mkdir()
    (tmp_path / "leaderboard" / "s.md").write_text("| suite | table |\n|---|---|\n| a | [a.md](a.md) |\n")
    page = tmp_path / "docs" / "p.md"
    page.write_text("Copied from [s](../leaderboard/s.md):\n\n| suite | table |\n|---|---|\n"
                    "| a | [a.md](../leaderboard/a.md) |\n")
    (table,) = markdown_tables(page)
    (source,) = markdown_tables(tmp_path / "leaderboard" / "s.md")
    assert table["rows"] == source["rows"] and SOURCE.search(table["before"]).group(1) == "../leaderboard/s.md"


# ---------------------------------------------------------------- links between the README and docs/

CODE = re.compile(r"```.*?```|`[^`\n]*`", re.S)
HEADING = re.compile(r"^#{1,6}\s+(.*?)\s*#*\s*$", re.M)


def anchors(page: Path) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation dropped, spaces to hyphens."""
    text = CODE.sub("", page.read_text())
    return {re.sub(r"[^\w\- ]", "", h.lower()).replace(" ", "-") for h in HEADING.findall(text)}


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(REPO)))
def test_relative_links_resolve(page):
    """Every relative link and image of the README and docs/ names a file (and heading) that exists."""
    for m in LINK.finditer(CODE.sub("", page.read_text())):
        target, _, anchor = m.group(2).partition("#")
        if re.match(r"^[a-z]+:", target):
            continue
        path = (page.parent / target).resolve() if target else page
        assert path.exists(), f"{page.relative_to(REPO)}: [{m.group(1)}]({m.group(2)}) names no file"
        if anchor and path.suffix == ".md":
            assert anchor in anchors(path), f"{page.relative_to(REPO)}: [{m.group(1)}]({m.group(2)}): no such heading"
