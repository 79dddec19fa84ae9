"""What the claims are judged on (:class:`Evidence`), and how they pick their suite and rows.

Shared by the paper's claims (:mod:`mos4d_bench.report.claims`) and the real-scan ranking
(:mod:`mos4d_bench.report.real_ranking`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import pandas as pd

from mos4d_bench.suites.intervals import SuiteScans
from mos4d_bench.suites.spec import ReportSpec


@dataclass
class Evidence:
    """What claims are judged on: each suite's table, ``[report]`` and per-scan counts, by file stem."""

    boards: dict[str, pd.DataFrame]
    reports: dict[str, ReportSpec]
    scans: dict[str, SuiteScans] = field(default_factory=dict)

    def serving(self, claim: str) -> list[str]:
        return [stem for stem, report in self.reports.items() if stem in self.boards and claim in report.claims]


def _ok(board: pd.DataFrame | None) -> pd.DataFrame:
    if board is None or board.empty:
        return pd.DataFrame(columns=["cell", "method", "iou_final", "oracle", "role"])
    ok = board[board["status"] == "ok"].copy()
    ok["iou_final"] = pd.to_numeric(ok["iou_final"], errors="coerce")
    ok["iou_online"] = pd.to_numeric(ok.get("iou_online"), errors="coerce")
    return ok[ok["iou_final"].notna()]


def _role(rows: pd.DataFrame, role: str) -> pd.DataFrame:
    return rows[rows["role"] == role] if "role" in rows else rows.iloc[0:0]


def _rivals(rows: pd.DataFrame, role: str) -> pd.DataFrame:
    found = _role(rows, role)
    return found[~found["oracle"].astype(bool)] if "oracle" in found else found


def complete(board: pd.DataFrame) -> bool:
    """Every cell with a part in the claims (a ``role``) finished under the current code: a table with a
    partial, not run, stale or failed one of them is read by no claim while another can serve it."""
    if "role" not in board or "status" not in board:
        return False
    roles = board[board["role"].notna()]
    return not roles.empty and bool((roles["status"] == "ok").all())


def _suite_for(ev: Evidence, claim: str) -> tuple[str | None, str | None]:
    """(the first complete test suite serving ``claim``, else the first test suite serving it; or None with
    the reason)."""
    names = ev.serving(claim)
    if not names:
        return None, "no suite in this leaderboard declares this claim"
    tested = [n for n in names if ev.reports[n].split == "test"]
    if not tested:
        return None, f"{', '.join(names)} declare it but none is on a test split ([report] split = \"test\")"
    return ([n for n in tested if complete(ev.boards[n])] or tested)[0], None
