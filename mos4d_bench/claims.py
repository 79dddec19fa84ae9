"""The paper's three claims, checked against the leaderboard's tables: ``leaderboard/claims.md``.

4DMOS (Mersch et al., RA-L 2022) claims that the approach (i) segments moving objects better
than the state of the art, (ii) generalizes to unseen environments without re-training, and
(iii) improves its predictions with the receding horizon and the binary Bayes filter. Each
check states what it compares, with the numbers; a claim whose rows did not run says so.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd


def _ok(board: pd.DataFrame | None) -> pd.DataFrame:
    if board is None or board.empty:
        return pd.DataFrame(columns=["cell", "method", "iou_final", "oracle"])
    ok = board[board["status"] == "ok"].copy()
    ok["iou_final"] = pd.to_numeric(ok["iou_final"], errors="coerce")
    ok["iou_online"] = pd.to_numeric(ok.get("iou_online"), errors="coerce")
    return ok[ok["iou_final"].notna()]


def _row(ok: pd.DataFrame, cell: str) -> pd.Series | None:
    rows = ok[ok["cell"] == cell]
    return rows.iloc[0] if len(rows) else None


def _not_run(board: pd.DataFrame | None, cells: list[str], suite: str) -> str:
    if board is None:
        return f"{suite} was not part of this leaderboard"
    errors = []
    for cell in cells:
        rows = board[board["cell"] == cell]
        errors.append(f"{cell}: {rows.iloc[0]['error'] if len(rows) and 'error' in rows else 'no such cell'}")
    return f"{suite}: " + "; ".join(errors)


def _verdict(holds: bool) -> str:
    return "holds" if holds else "does not hold"


def claim_state_of_the_art(boards: dict[str, pd.DataFrame]) -> dict[str, Any]:
    name, board = "synthetic-benchmark-v1", boards.get("synthetic-benchmark-v1")
    ok = _ok(board)
    ours = ok[ok["method"] == "mos4d"]
    others = ok[(ok["method"] != "mos4d") & ~ok["oracle"].astype(bool)]
    if ours.empty or others.empty:
        return {"verdict": "not run", "numbers": _not_run(board, ["mos4d"], name), "source": name}
    best = others.loc[others["iou_final"].idxmax()]
    mine = ours.iloc[0]
    return {"verdict": _verdict(mine["iou_final"] > best["iou_final"]),
            "numbers": f"4DMOS final IoU_MOS {mine['iou_final']:.4f} vs the best other non-oracle method "
                       f"{best['cell']} {best['iou_final']:.4f} (every row: {name}.md)", "source": name}


def claim_generalization(boards: dict[str, pd.DataFrame]) -> dict[str, Any]:
    name, board = "synthetic-generalization-v1", boards.get("synthetic-generalization-v1")
    ok = _ok(board)
    urban, park = _row(ok, "mos4d_train=urban"), _row(ok, "mos4d_train=park")
    rivals = ok[~ok["oracle"].astype(bool) & ~ok["cell"].str.contains("park") & (ok["method"] != "mos4d")]
    if urban is None or rivals.empty:
        return {"verdict": "not run", "numbers": _not_run(board, ["mos4d_train=urban"], name), "source": name}
    best = rivals.loc[rivals["iou_final"].idxmax()]
    text = (f"urban-trained 4DMOS on park {urban['iou_final']:.4f} vs the best other method without park training "
            f"{best['cell']} {best['iou_final']:.4f}")
    if park is not None and park["iou_final"] > 0:
        text += f"; park-trained 4DMOS {park['iou_final']:.4f} (urban-trained keeps {urban['iou_final'] / park['iou_final']:.0%})"
    for other in sorted({c.split("_train=")[0] for c in ok["cell"] if "_train=" in c} - {"mos4d"}):
        o_urban, o_park = _row(ok, f"{other}_train=urban"), _row(ok, f"{other}_train=park")
        if o_urban is not None and o_park is not None and o_park["iou_final"] > 0:
            text += f"; {other} keeps {o_urban['iou_final'] / o_park['iou_final']:.0%} ({o_urban['iou_final']:.4f} vs {o_park['iou_final']:.4f})"
    bench = _row(_ok(boards.get("synthetic-benchmark-v1")), "mos4d")
    if bench is not None:
        text += f"; the same model on urban {bench['iou_final']:.4f}"
    return {"verdict": _verdict(urban["iou_final"] > best["iou_final"]), "numbers": text, "source": name}


def claim_receding_bayes(boards: dict[str, pd.DataFrame]) -> dict[str, Any]:
    name, board = "ablation-v1", boards.get("ablation-v1")
    ok = _ok(board)
    bayes = _row(ok, "bayes")
    rivals = {c: _row(ok, c) for c in ("online", "latest", "window")}
    rivals = {c: r for c, r in rivals.items() if r is not None}
    if bayes is None or not rivals:
        return {"verdict": "not run", "numbers": _not_run(board, ["bayes", "online", "latest", "window"], name), "source": name}
    text = f"Bayes filter {bayes['iou_final']:.4f}; " + ", ".join(f"{c} {r['iou_final']:.4f}" for c, r in rivals.items())
    text += f"; the bayes cell's own online IoU {bayes['iou_online']:.4f}"
    sweep = _ok(boards.get("receding-prior-sweep-v1"))
    if not sweep.empty and "param.prior" in sweep:
        best = sweep.loc[sweep["iou_final"].idxmax()]
        text += f"; best prior in the sweep: {best['cell']} {best['iou_final']:.4f}"
    return {"verdict": _verdict(all(bayes["iou_final"] > r["iou_final"] for r in rivals.values())), "numbers": text,
            "source": name}


CLAIMS = [
    ("(i) 4DMOS segments moving objects better than the state of the art", claim_state_of_the_art),
    ("(ii) it generalizes to an unseen environment without re-training", claim_generalization),
    ("(iii) the receding horizon with the binary Bayes filter improves the segmentation", claim_receding_bayes),
]


def check_claims(boards: dict[str, pd.DataFrame]) -> list[dict[str, Any]]:
    """One record per claim: ``claim``, ``verdict`` (holds / does not hold / not run), ``numbers``, ``source``."""
    return [{"claim": text, **check(boards)} for text, check in CLAIMS]


def write_claims(boards: dict[str, pd.DataFrame], out: str | Path) -> Path:
    out = Path(out)
    lines = ["# The paper's claims on the synthetic benchmark", "",
             "Checked by `mos4d-bench leaderboard` against the tables next to this file (final IoU_MOS).", "",
             "| claim | verdict | numbers | table |", "|---|---|---|---|"]
    for c in check_claims(boards):
        table = f"[{c['source']}]({c['source']}.md)" if c["source"] in boards else c["source"] + " (not in this leaderboard)"
        lines.append(f"| {c['claim']} | **{c['verdict']}** | {c['numbers'].replace('|', '/')} | {table} |")
    path = out / "claims.md"
    out.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path
