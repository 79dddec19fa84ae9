"""A rebuilt table against the one it replaces: which cells reproduced the committed numbers.

A fresh clone re-makes a committed table with ``mos4d-bench leaderboard --suites NAME``; before the
new table overwrites the old one, each cell's IoU_MOS is compared with the committed row of the same
cell. Same code, weights and world bytes give the same numbers. The synthetic world's bytes are
not identical across machines, though: its ray casting (Embree) hits a few points per scan
differently on another CPU, so a cell re-run elsewhere moves by a few thousandths on a 100-scan
validation sequence and by less on the 800-scan test split, well inside the intervals.
:data:`TOLERANCE` is the change accepted as reproduced; the largest change is always printed, and
anything beyond the tolerance is named.

>>> old = pd.DataFrame({"cell": ["a", "b"], "status": ["ok", "ok"], "iou_final": [0.5, 0.4], "iou_online": [0.5, 0.4]})
>>> new = old.assign(iou_final=[0.5004, 0.38])
>>> r = compare_boards(old, new)
>>> r.reproduced, [c["cell"] for c in r.changed]
(['a'], ['b'])
>>> for part in r.describe("t").split("; "):
...     print(part)
t: 1 of 2 cells reproduce the committed table (|change| <= 0.01 IoU_MOS, largest -0.0200: b iou_final)
changed: b iou_final 0.4000 -> 0.3800 (-0.0200)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import pandas as pd

TOLERANCE = 0.01  # IoU_MOS: above the machine-to-machine change of the world's bytes, below any interval's half-width
COLUMNS = ("iou_final", "iou_online")


def _size(change: dict[str, Any]) -> float:
    return abs(change["new"] - change["old"])


@dataclass
class Reproduction:
    """Each compared cell's largest change against the committed table; which are within :data:`TOLERANCE`."""

    compared: list[tuple[str, dict[str, Any] | None]] = field(default_factory=list)  # None: nothing numeric
    new: list[str] = field(default_factory=list)  # no ok row in the committed table to compare with
    lost: list[str] = field(default_factory=list)  # ok when committed, not ok now

    @property
    def reproduced(self) -> list[str]:
        return [cell for cell, change in self.compared if change is None or _size(change) <= TOLERANCE]

    @property
    def changed(self) -> list[dict[str, Any]]:
        return [change for _, change in self.compared if change is not None and _size(change) > TOLERANCE]

    @property
    def largest(self) -> dict[str, Any] | None:
        return max((change for _, change in self.compared if change is not None), key=_size, default=None)

    def describe(self, name: str) -> str:
        text = (f"{name}: {len(self.reproduced)} of {len(self.compared)} cells reproduce the committed table "
                f"(|change| <= {TOLERANCE:g} IoU_MOS")
        if self.largest is not None:
            c = self.largest
            text += f", largest {c['new'] - c['old']:+.4f}: {c['cell']} {c['column']}"
        text += ")"
        if self.changed:
            text += "; changed: " + ", ".join(
                f"{c['cell']} {c['column']} {c['old']:.4f} -> {c['new']:.4f} ({c['new'] - c['old']:+.4f})"
                for c in self.changed)
        if self.lost:
            text += "; ok when committed, not now: " + ", ".join(self.lost)
        if self.new:
            text += "; not in the committed table: " + ", ".join(self.new)
        return text


def _ok_rows(board: pd.DataFrame) -> pd.DataFrame:
    rows = board[board["status"] == "ok"] if "status" in board else board
    return rows.drop_duplicates("cell").set_index("cell")


def compare_boards(committed: pd.DataFrame, rebuilt: pd.DataFrame) -> Reproduction:
    """Compare every cell that is ``ok`` in ``rebuilt`` with its committed row (IoU_MOS final and online)."""
    old, now = _ok_rows(committed), _ok_rows(rebuilt)
    result = Reproduction(lost=[c for c in old.index if c in set(rebuilt["cell"]) and c not in now.index])
    for cell, row in now.iterrows():
        if cell not in old.index:
            result.new.append(str(cell))
            continue
        changes = []
        for column in COLUMNS:
            if column not in row or column not in old.columns:
                continue
            a, b = pd.to_numeric(old.at[cell, column], errors="coerce"), pd.to_numeric(row[column], errors="coerce")
            if not (pd.isna(a) or pd.isna(b)):
                changes.append({"cell": str(cell), "column": column, "old": float(a), "new": float(b)})
        result.compared.append((str(cell), max(changes, key=_size, default=None)))
    return result
