"""One suite's report in ``leaderboard/``: ``NAME.csv``, ``NAME.md`` (provenance, intervals, commits), plots.

A suite's ``[report]`` section (:class:`~mos4d_bench.suites.spec.ReportSpec`) says how it is shown.
"""

from __future__ import annotations

import hashlib
import json
import re
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mos4d_bench.provenance import git_commit, machine, package_versions
from mos4d_bench.report.map_report import map_figures, map_lines, shown_maps
from mos4d_bench.report.published import comparison, published_lines, published_rows, with_published_rows
from mos4d_bench.results import read_json
from mos4d_bench.sim.world import WORLD_VERSION
from mos4d_bench.suites import suites_dir
from mos4d_bench.suites.board import draw_sweep, sweep_keys, to_markdown, with_params
from mos4d_bench.suites.by_range import range_table, write_range_table
from mos4d_bench.suites.census import CENSUS_SUFFIX, suite_census
from mos4d_bench.suites.files import expand_cells
from mos4d_bench.suites.intervals import FP_SHARE, SuiteScans
from mos4d_bench.suites.maps import SuiteMaps
from mos4d_bench.suites.models import shown_path
from mos4d_bench.suites.spec import Compare, Paired, ReportSpec, Suite
from mos4d_bench.viz.plots import grid_bar_chart


class LeaderboardError(ValueError):
    """A suite that cannot be shown (not run yet, a bad ``[report]``)."""


def check_report(suite: Suite) -> ReportSpec:
    """The suite's ``[report]`` (its keys were checked when it was loaded); raises when it names a published
    table there is none of."""
    if suite.report.published:
        try:
            published_rows(suite.report.published)
        except ValueError as exc:
            raise LeaderboardError(f"{suite.path}: {exc}") from None
    return suite.report


def dataset_text(suite: Suite, data: str | Path | None = None) -> str:
    ds = suite.dataset
    if data is not None:
        where = f"`{shown_path(data)}` ({ds.format})"
    elif ds.root:
        where = f"`{shown_path(ds.root)}` ({ds.format})"
    else:
        syn = {"domain": "urban", "sensor": "hdl64", "preset": "default", **(ds.synthetic or {})}
        where = (f"synthetic {syn['domain']} world, {syn['sensor']}, preset {syn['preset']} "
                 f"(world version {WORLD_VERSION})")
    frames = ds.frames
    if isinstance(frames, dict):
        span = "; ".join(f"{s}: frames [{a}, {b})" for s, (a, b) in frames.items())
    elif frames:
        span = f"frames [{frames[0]}, {frames[1]}) of each"
    else:
        span = "every scan"
    return f"{where}; sequences {', '.join(ds.sequences)}; {span}"


def models_used(run_dir: Path) -> dict[str, dict[str, Any]]:
    """The models the suite's cells used (weights, source, sha256, command), from their records."""
    found: dict[str, dict[str, Any]] = {}
    for path in sorted(run_dir.glob("*/summary.json")) + sorted(run_dir.glob("*/error.json")):
        try:
            cell = read_json(path).get("cell") or {}
        except (OSError, ValueError):
            continue
        for name, record in (cell.get("models") or {}).items():
            found.setdefault(name, record)
    return found


def suite_ref(suite: Suite, short: bool = False) -> str:
    """``suites/NAME.toml`` (or ``NAME`` when ``short``) for the repository's suites, else the file's path."""
    path = Path(suite.path)
    if path.parent.resolve() == suites_dir().resolve():
        return path.stem if short else f"suites/{path.name}"
    return str(path)


# Provenance lines that describe the build, not the table: the checkout's commit (with the package
# versions), the machine and the date of the regeneration (see same_but_build).
CODE_LINE, MACHINE_LINE, DATE_LINE = BUILD_LINES = ("- code: git ", "- machine: ", "- date: ")


def provenance_lines(suite: Suite, run_dir: Path, data: str | Path | None = None) -> list[str]:
    versions = package_versions()
    path = Path(suite.path)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:12] if path.is_file() else "?"
    ev = suite.evaluation
    max_range = ev.max_range
    lines = [
        f"- suite: `{suite_ref(suite)}` ({suite.name} version {suite.version}, file sha256 {digest})",
        f"- dataset: {dataset_text(suite, data)}",
        f"- evaluation: points from {ev.min_range} m to "
        f"{'any range' if max_range in (None, float('inf')) else f'{max_range} m'} from the sensor",
    ]
    for name, m in models_used(run_dir).items():
        state = f"sha256 {m['sha256'][:12]}" if m.get("sha256") else "not trained yet"
        lines.append(f"- model `{name}`: {m['source']} weights `{shown_path(m['weights'])}` ({state}); "
                     f"made by `{m['command']}`")
    shown = ", ".join(f"{k} {v}" for k, v in versions.items() if v)
    lines += [f"{CODE_LINE}{git_commit()}; {shown}",
              f"{MACHINE_LINE}{machine()} (latency is this machine's, under its load then)",
              f"{DATE_LINE}{datetime.now(timezone.utc).isoformat(timespec='seconds')}"]
    return lines


def compared(board: pd.DataFrame, other: pd.DataFrame, spec: Compare) -> pd.DataFrame:
    """``board`` with ``COLUMN_LABEL`` (the other suite's value of the same cell) and ``delta_COLUMN``."""
    label = spec.label
    board = board.copy()
    for col in spec.columns:
        values = dict(zip(other["cell"], other[col])) if col in other else {}
        board[f"{col}_{label}"] = [values.get(c) for c in board["cell"]]
        base = pd.to_numeric(board[f"{col}_{label}"], errors="coerce")
        board[f"delta_{col}"] = pd.to_numeric(board[col], errors="coerce") - base
    return board


def with_interval_text(board: pd.DataFrame, columns: list[str]) -> pd.DataFrame:
    """``iou_final`` (and ``iou_online``, ``fp_static_share``...) shown as ``0.3299 [0.2901, 0.3620]`` where
    the board has its interval."""
    shown = board.copy()
    for col in ("iou_final", "iou_online", *FP_SHARE.values()):
        if col in columns and col in shown and f"{col}_lo" in shown:  # no cell finished: no column
            shown[col] = [f"{v:.4f} [{lo:.4f}, {hi:.4f}]" if np.isfinite(lo) and np.isfinite(hi) else
                          ("" if pd.isna(v) else f"{v:.4f}")
                          for v, lo, hi in zip(pd.to_numeric(shown[col], errors="coerce"),
                                               pd.to_numeric(shown[f"{col}_lo"], errors="coerce").fillna(np.nan),
                                               pd.to_numeric(shown[f"{col}_hi"], errors="coerce").fillna(np.nan))]
    return shown


def with_fp_columns(columns: list[str], board: pd.DataFrame) -> list[str]:
    """The report's columns with ``fp_static_share`` (final, online) beside IoU_MOS, where the board has them
    and the suite does not place them itself: false alarms on static structure belong on every table."""
    shares = [c for c in FP_SHARE.values() if c in board and c not in columns]
    if not shares:
        return columns
    after = [c for c in ("iou_final", "iou_online") if c in columns]
    at = columns.index(after[-1]) + 1 if after else len(columns)
    return columns[:at] + shares + columns[at:]


def interval_lines(suite: Suite, board: pd.DataFrame, scans: SuiteScans | None) -> list[str]:
    """How the intervals were made, and the widest half-width among the non-oracle cells."""
    boot = suite.report.bootstrap
    if "iou_final_lo" not in board or not pd.to_numeric(board["iou_final_lo"], errors="coerce").notna().any():
        return ["- intervals: none (no per-scan counts)"]
    real = board[~board["oracle"].astype(bool)] if "oracle" in board else board
    hi, lo = (pd.to_numeric(real[f"iou_final_{end}"], errors="coerce") for end in ("hi", "lo"))
    half = (hi - lo) / 2
    n = f" over {scans.n_scans} scans" if scans is not None and scans.n_scans else ""
    return [f"- intervals: {boot.describe()}{n}; widest half-width of a non-oracle final IoU_MOS: {half.max():.4f}"]


def fp_share_lines(suite: Suite, board: pd.DataFrame) -> list[str]:
    """What ``fp_static_share`` is, where the table has it."""
    if FP_SHARE["final"] not in board:
        return []
    return [f"- fp_static_share: static points (labelled, inside the evaluation range) marked moving, over all "
            f"of them, final and online, intervals as above; counted from each cell's per-scan counts and the "
            f"suite's label census (`{suite.stem}.census.csv.gz`)"]


def revalidation_lines(board: pd.DataFrame) -> list[str]:
    """Which current rows were revalidated rather than re-run (:mod:`mos4d_bench.suites.revalidate`), by commit."""
    if "revalidation" not in board:
        return []
    groups: dict[str, list[dict[str, Any]]] = {}
    for text, status in zip(board["revalidation"], board["status"]):
        record = json.loads(text) if isinstance(text, str) and text else {}
        if record.get("ok") and status == "ok":
            groups.setdefault(str(record.get("commit")), []).append(record)
    lines = []
    for commit, records in sorted(groups.items()):
        scans = sorted({r["scans"] for r in records})
        span = f"{scans[0]}" if len(scans) == 1 else f"{scans[0]}-{scans[-1]}"
        lines.append(f"- revalidated, not re-run: {len(records)} cell(s) at commit {commit}, each on {span} of its "
                     f"{records[0]['of']} scans (final and online counts identical to the committed ones); their "
                     "figures, latency included, are from the run at the commit in the table")
    return lines


def paired_lines(board: pd.DataFrame, scans: SuiteScans | None, spec: Paired) -> list[str]:
    """``[report] paired = { axis = "poses", reference = "file" }``: every cell against the cell that differs
    only in ``axis`` (set to ``reference``), as a paired difference of final IoU_MOS on the same scans."""
    axis, reference = spec.axis, spec.reference
    pattern = re.compile(rf"(^|_){re.escape(axis)}=[^_]+")
    ok = set(board.loc[board["status"] == "ok", "cell"]) if "status" in board else set(board["cell"])
    rows = []
    for cell in board["cell"]:
        ref = pattern.sub(lambda m: f"{m.group(1)}{axis}={reference}", cell)
        if ref == cell or cell not in ok or ref not in ok:
            continue
        if scans is None or cell not in scans.counts or ref not in scans.counts:
            rows.append(f"| {cell} | {ref} | no per-scan counts |")
            continue
        point, lo, hi = scans.difference(cell, ref)
        rows.append(f"| {cell} | {ref} | {point:+.4f} [{lo:+.4f}, {hi:+.4f}] |")
    if not rows:
        return []
    return ["", f"Paired differences to {axis} = {reference} (final IoU_MOS, same method and scans, 95 % interval):",
            "", "| cell | against | difference |", "|---|---|---|", *rows, ""]


def write_suite_report(suite: Suite, board: pd.DataFrame, out: Path, run_dir: Path,
                       compare_board: pd.DataFrame | None = None, data: str | Path | None = None,
                       scans: SuiteScans | None = None, maps: SuiteMaps | None = None) -> list[Path]:
    """``NAME.csv``, ``NAME.md``, ``NAME.png`` (and ``NAME-sweep.png``; a map-scored suite's ``NAME-map.png``)."""
    report = check_report(suite)
    stem = suite.stem
    out.mkdir(parents=True, exist_ok=True)
    board = with_params(board, settings=sweep_keys(report.sweep))  # the csv names what a sweep ran at
    columns = with_fp_columns(list(report.columns), board)
    columns += [] if "commit" in columns else ["commit"]  # every row says which code produced it
    if compare_board is not None and report.compare:
        board = compared(board, compare_board, report.compare)
        label = report.compare.label
        for col in report.compare.columns:
            at = columns.index(col) + 1 if col in columns else len(columns)
            columns[at:at] = [f"{col}_{label}", f"delta_{col}"]
    written = [out / f"{stem}.csv", out / f"{stem}.md"]
    board.to_csv(written[0], index=False)
    figures = map_figures(suite, board, out, run_dir) if suite.maps else []
    if not suite.maps and "iou_final" in board and pd.to_numeric(board["iou_final"], errors="coerce").notna().any():
        bar = grid_bar_chart(board, out / f"{stem}.png", title=report.title)
        figures += [bar] if bar else []
    if report.sweep:
        figure = draw_sweep(board, report.sweep, out / f"{stem}-sweep.png", report.title)
        figures += [figure] if figure else []
    failed = int((board.get("status") != "ok").sum()) if "status" in board else 0
    lines = [f"# {report.title}", ""]
    if report.paper:
        lines += [f"Reproduces: {report.paper} of Mersch et al., RA-L 2022 (4DMOS), on this suite's data.", ""]
    if suite.description:
        lines += [suite.description, ""]
    lines += provenance_lines(suite, run_dir, data)
    if "pose_source" in board:  # which poses the methods got (mos4d_bench.datasets.poses)
        lines.append(f"- poses: {'; '.join(sorted(set(board['pose_source'].dropna().astype(str)))) or 'none'}")
    lines += interval_lines(suite, board, scans)
    lines += fp_share_lines(suite, board)
    lines += map_lines(suite, maps) if suite.maps else []
    lines += revalidation_lines(board)
    if report.split:
        lines.append(f"- split: {report.split}")
    lines += [f"- regenerate: `mos4d-bench leaderboard --suites {suite_ref(suite, short=True)}`", ""]
    if failed:
        lines += [f"**{failed} cell(s) failed, stale or not run** (the error column says why: e.g. weights not "
                  "trained yet, or the code changed since the cell ran).", ""]
        columns += [] if "error" in columns else ["error"]
    shown = with_interval_text(shown_maps(board) if suite.maps else board, columns)
    if "method" not in columns:  # to_markdown marks oracles and imported rows in the method column
        for mark in ("oracle", "imported"):
            if mark in shown:
                flags = shown[mark].fillna(False).astype(bool)
                shown["cell"] = [f"{c} ({mark})" if o else c for c, o in zip(shown["cell"], flags)]
    if report.published:  # the paper's rows: after the ranked ones, unranked and marked
        shown = with_published_rows(shown, report.published)
    lines.append(to_markdown(shown, [c for c in columns if c in shown]))
    if report.paired:
        lines += paired_lines(board, scans, report.paired)
    if report.by_range:
        written += by_range_files(suite, board, out, run_dir, data)
        lines += ["", f"By range: [{stem}-by-range.md]({stem}-by-range.md).", ""]
    if report.published:
        lines += published_lines(board, report.published) + [""]
        written.append(out / f"{stem}-published.csv")
        comparison(board, report.published).to_csv(written[-1], index=False)
    lines += [f"![{stem}]({f.name})" for f in figures]
    text = "\n".join(lines).rstrip() + "\n"
    if not (written[1].is_file() and same_but_build(written[1].read_text(), text)):
        written[1].write_text(text)
    return written + figures


def by_range_files(suite: Suite, board: pd.DataFrame, out: Path, run_dir: Path,
                   data: str | Path | None) -> list[Path]:
    """``NAME-by-range.csv/.md`` from the cells in ``run_dir`` and the suite's committed label census."""
    stem = suite.stem
    cells = expand_cells(suite, run_dir, data, resolve=False)
    ok = set(board.loc[board["status"] == "ok", "cell"]) if "status" in board else set()
    census = suite_census(suite, out / f"{stem}{CENSUS_SUFFIX}", data, count=False)
    return write_range_table(range_table(cells, ok, census), out / f"{stem}-by-range.csv",
                             out / f"{stem}-by-range.md", report_title(suite))


def report_title(suite: Suite) -> str:
    return suite.report.title or suite.title


def same_but_build(old: str, new: str) -> bool:
    """True when two tables differ only in their build lines.

    A table whose rows, intervals, models and settings did not change keeps its file as committed:
    the build lines it has still describe a build that made these very rows, and regenerating the
    whole leaderboard then changes only the tables that changed.
    """
    def kept(text: str) -> list[str]:
        return [line for line in text.splitlines() if not line.startswith(BUILD_LINES)]

    return kept(old) == kept(new)

