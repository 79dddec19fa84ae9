"""Copies of leaderboard tables in several Markdown files: the README and pages in docs/, refreshed together."""

import pytest

from mos4d_bench.report.readme import ReadmeError, pages, sync_copies, sync_pages

SOURCE = "# t\n\n| suite | table |\n|---|---|\n| a | [a-v1.md](a-v1.md) |\n| b | [b-v1.md](b-v1.md) |\n"
STALE = "| suite | table |\n|---|---|\n| a | old |\n"


def layout(tmp_path):
    (tmp_path / "leaderboard").mkdir()
    (tmp_path / "leaderboard" / "README.md").write_text(SOURCE)
    (tmp_path / "docs").mkdir()
    readme, page = tmp_path / "README.md", tmp_path / "docs" / "leaderboard.md"
    readme.write_text(f"# P\n\nEvery suite (from [lb](leaderboard/README.md)):\n\n{STALE}\nAfter.\n")
    page.write_text(f"# Docs\n\nEvery suite (from [lb](../leaderboard/README.md)):\n\n{STALE}\nAfter.\n")
    return readme, page


def test_each_file_gets_the_rows_with_links_for_its_own_folder(tmp_path):
    readme, page = layout(tmp_path)
    assert sync_pages([readme, page], tmp_path / "leaderboard") == [readme, page]
    assert "| a | [a-v1.md](leaderboard/a-v1.md) |" in readme.read_text()
    assert "| b | [b-v1.md](../leaderboard/b-v1.md) |" in page.read_text()
    assert page.read_text().startswith("# Docs\n\nEvery suite") and page.read_text().endswith("\n\nAfter.\n")
    assert sync_pages([readme, page], tmp_path / "leaderboard") == []  # current: nothing rewritten


def test_one_file_as_before(tmp_path):
    readme, page = layout(tmp_path)
    before = page.read_text()
    assert sync_pages(readme, tmp_path / "leaderboard") == [readme]  # a single path, as --readme FILE gives
    assert page.read_text() == before
    assert sync_copies(page, tmp_path / "leaderboard") == ["../leaderboard/README.md"]


def test_a_broken_copy_in_one_file_leaves_every_file_as_it_was(tmp_path):
    readme, page = layout(tmp_path)
    page.write_text(page.read_text().replace("../leaderboard/README.md", "../leaderboard/gone.md"))
    before = readme.read_text(), page.read_text()
    with pytest.raises(ReadmeError, match="gone.md, which does not exist"):
        sync_pages([readme, page], tmp_path / "leaderboard")
    assert (readme.read_text(), page.read_text()) == before


def test_pages_names_each_file_once(tmp_path):
    readme, page = layout(tmp_path)
    assert pages([readme, page, tmp_path / "docs" / ".." / "README.md"]) == [readme, page]
    assert pages(None) == [] and pages(str(readme)) == [readme]
