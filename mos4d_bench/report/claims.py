"""The paper's three claims, judged against the leaderboard's suites: ``leaderboard/claims.md``.

4DMOS (Mersch et al., RA-L 2022) claims that the approach (i) segments moving objects better
than the state of the art, (ii) generalizes to unseen environments without re-training, and
(iii) improves its predictions with the receding horizon and the binary Bayes filter.

A claim *holds* only when the paired 95 % interval of every difference it rests on lies
above zero, *does not hold* when one lies below, and is *inconclusive* otherwise (or when the
per-scan counts for intervals are missing). Claims are judged on test data only: a suite
says it serves a claim (``[report] claims = [...]``) and is on a test split
(``[report] split = "test"``); its ``[[methods]]`` say what part each plays (``role``):

- ``state-of-the-art``: ``proposed`` against every ``baseline``.
- ``generalization``: ``proposed:transfer`` (trained on another domain) against every
  ``baseline:transfer``; ``proposed:target`` (trained on this domain) for what the transfer
  keeps; a method's ``baseline:transfer`` / ``baseline:target`` pair, likewise.
- ``successor`` (beyond the paper): ``successor`` (MapMOS, the authors' next method) against
  ``proposed``, on the same test scans: whether the field's successor is better, paired.
- ``receding-horizon``: ``proposed`` (the Bayes filter at the prior chosen on validation)
  against every ``baseline`` (online, newest prediction, non-overlapping windows), with
  ``proposed:paper-prior`` (the paper's p0) beside it; ``sweep`` cells for the best prior: with
  ``[report] chosen_on = "VALIDATION-SUITE"``, per window variant the prior chosen there, its IoU
  on test and the paired difference to the test's best prior (information, not the verdict).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd

from mos4d_bench.report.evidence import Evidence, _ok, _rivals, _role, _suite_for
from mos4d_bench.report.real_ranking import claim_real_ranking
from mos4d_bench.scoring.bootstrap import verdict
from mos4d_bench.suites.board import ran_settings
from mos4d_bench.suites.intervals import SuiteScans


def _not_run(board: pd.DataFrame | None, role: str, suite: str) -> str:
    if board is None:
        return f"{suite} was not part of this leaderboard"
    rows = _role(board, role)
    errors = [f"{r['cell']}: {r.get('error') or r.get('status')}" for _, r in rows.iterrows()]
    return f"{suite}: " + ("; ".join(errors) if errors else f"no cell with role {role!r}")


def _fmt(point: float, lo: float, hi: float) -> str:
    return f"{point:+.4f} [{lo:+.4f}, {hi:+.4f}]"


def _iou_value(scans: SuiteScans | None, row: pd.Series) -> str:
    if scans is not None and row["cell"] in scans.counts:
        point, lo, hi = scans.interval(row["cell"])
        return f"{point:.4f} [{lo:.4f}, {hi:.4f}]"
    return f"{row['iou_final']:.4f}"


def _iou_text(scans: SuiteScans | None, row: pd.Series) -> str:
    return f"{row['cell']} {_iou_value(scans, row)}"


def _against(ev: Evidence, stem: str, mine: pd.Series, rivals: pd.DataFrame) -> tuple[str, list[str]]:
    """The verdict of ``mine`` beating every rival (paired intervals), and one text per rival."""
    scans = ev.scans.get(stem)
    verdicts, texts = [], []
    for _, rival in rivals.sort_values("iou_final", ascending=False).iterrows():
        if scans is None or mine["cell"] not in scans.counts or rival["cell"] not in scans.counts:
            verdicts.append("inconclusive")
            texts.append(f"vs {rival['cell']} {mine['iou_final'] - rival['iou_final']:+.4f} "
                         "(no per-scan counts: no interval)")
            continue
        point, lo, hi = scans.difference(mine["cell"], rival["cell"])
        verdicts.append(verdict(lo, hi))
        texts.append(f"vs {rival['cell']} {_fmt(point, lo, hi)}")
    if "does not hold" in verdicts:
        return "does not hold", texts
    return ("holds" if verdicts and all(v == "holds" for v in verdicts) else "inconclusive"), texts


def _header(ev: Evidence, stem: str) -> str:
    scans = ev.scans.get(stem)
    return f"on {scans.n_scans} test scans; " if scans is not None and scans.n_scans else ""


def _role_against(ev: Evidence, claim: str, mine_role: str, rival_role: str, lead: str) -> dict[str, Any]:
    """``claim``'s verdict: the ``mine_role`` row of the suite serving it against every ``rival_role`` row
    (oracles left out), paired."""
    stem, why = _suite_for(ev, claim)
    if stem is None:
        return {"verdict": "not run", "numbers": why, "source": None}
    ok = _ok(ev.boards[stem])
    ours, rivals = _role(ok, mine_role), _rivals(ok, rival_role)
    if ours.empty or rivals.empty:
        missing = mine_role if ours.empty else rival_role
        return {"verdict": "not run", "numbers": _not_run(ev.boards[stem], missing, stem), "source": stem}
    mine = ours.iloc[0]
    result, texts = _against(ev, stem, mine, rivals)
    text = f"{_header(ev, stem)}final IoU_MOS {_iou_text(ev.scans.get(stem), mine)}; {lead} " + "; ".join(texts)
    return {"verdict": result, "numbers": text, "source": stem}


def claim_state_of_the_art(ev: Evidence) -> dict[str, Any]:
    return _role_against(ev, "state-of-the-art", "proposed", "baseline", "paired differences")


def claim_successor(ev: Evidence) -> dict[str, Any]:
    return _role_against(ev, "successor", "successor", "proposed", "paired difference")


def claim_generalization(ev: Evidence) -> dict[str, Any]:
    stem, why = _suite_for(ev, "generalization")
    if stem is None:
        return {"verdict": "not run", "numbers": why, "source": None}
    ok = _ok(ev.boards[stem])
    transfer = _role(ok, "proposed:transfer")
    target = _role(ok, "proposed:target")
    rivals = _rivals(ok, "baseline:transfer")
    if transfer.empty or rivals.empty:
        return {"verdict": "not run", "numbers": _not_run(ev.boards[stem], "proposed:transfer", stem), "source": stem}
    mine = transfer.iloc[0]
    result, texts = _against(ev, stem, mine, rivals)
    text = (f"{_header(ev, stem)}trained on another domain: {_iou_text(ev.scans.get(stem), mine)}; "
            "paired differences to methods without training on this domain " + "; ".join(texts))
    if not target.empty and target.iloc[0]["iou_final"] > 0:
        home = target.iloc[0]
        scans = ev.scans.get(stem)
        text += (f"; trained here: {_iou_text(scans, home)} "
                 f"(the transfer keeps {mine['iou_final'] / home['iou_final']:.0%}")
        if scans is not None and home["cell"] in scans.counts and mine["cell"] in scans.counts:
            # What training on the target domain buys, paired on the same scans.
            text += f"; training here adds {_fmt(*scans.difference(home['cell'], mine['cell']))}"
        text += ")"
    base_target = _role(ok, "baseline:target")
    for method in sorted(set(base_target.get("method", []))):
        away, home = rivals[rivals["method"] == method], base_target[base_target["method"] == method]
        if len(away) and len(home) and home.iloc[0]["iou_final"] > 0:
            u, t = away.iloc[0]["iou_final"], home.iloc[0]["iou_final"]
            text += f"; {method} keeps {u / t:.0%} ({u:.4f} vs {t:.4f})"
    return {"verdict": result, "numbers": text, "source": stem}


def claim_receding_bayes(ev: Evidence) -> dict[str, Any]:
    stem, why = _suite_for(ev, "receding-horizon")
    judged = [stem] if stem and not _role(_ok(ev.boards[stem]), "proposed").empty else \
        [s for s in ev.serving("receding-horizon") if ev.reports[s].split == "test"
         and not _role(_ok(ev.boards[s]), "proposed").empty]
    if not judged:
        return {"verdict": "not run", "numbers": why or "no test suite with a proposed row serves this claim",
                "source": stem}
    stem = judged[0]
    ok = _ok(ev.boards[stem])
    bayes, rivals = _role(ok, "proposed"), _rivals(ok, "baseline")
    if bayes.empty or rivals.empty:
        return {"verdict": "not run", "numbers": _not_run(ev.boards[stem], "proposed", stem), "source": stem}
    mine = bayes.iloc[0]
    result, texts = _against(ev, stem, mine, rivals)
    text = (f"{_header(ev, stem)}Bayes filter at the validated prior {_iou_text(ev.scans.get(stem), mine)} "
            f"(its own online IoU {mine['iou_online']:.4f}); paired differences " + "; ".join(texts))
    paper = _role(ok, "proposed:paper-prior")
    if not paper.empty:
        _, paper_texts = _against(ev, stem, paper.iloc[0], rivals)
        text += f"; at the paper's prior: {_iou_text(ev.scans.get(stem), paper.iloc[0])}, " + "; ".join(paper_texts)
    for other in ev.serving("receding-horizon"):
        sweep = _role(_ok(ev.boards[other]), "sweep")
        report = ev.reports[other]
        if not sweep.empty and report.chosen_on in ev.boards:
            text += "; " + _prior_choice(ev, other)
        elif not sweep.empty:
            best = sweep.loc[sweep["iou_final"].idxmax()]
            split = report.split if report.split is not None else "?"
            text += f"; best prior in {other} ({split}): {_iou_text(ev.scans.get(other), best)}"
    return {"verdict": result, "numbers": text, "source": stem}


def _variants(rows: pd.DataFrame, x: str) -> dict[str, pd.DataFrame]:
    """A sweep's cells by the settings they ran at other than ``x`` (one window variant each), with
    ``x``'s value as a column ``swept``."""
    rows = rows.copy()
    ran = ran_settings(rows)
    rows["swept"] = [r.get(x, row.get(f"param.{x}")) for r, (_, row) in zip(ran, rows.iterrows())]
    rows["variant"] = [json.dumps({k: v for k, v in r.items() if k != x}, sort_keys=True) for r in ran]
    return dict(list(rows.groupby("variant", sort=False)))


def _prior_choice(ev: Evidence, stem: str) -> str:
    """Per window variant of a test sweep, the prior its validation sweep (``[report] chosen_on``)
    chose, that prior's IoU on test, and the test's own best prior with the paired difference:
    what choosing on validation costs on held-out scans."""
    report = ev.reports[stem]
    x, chosen_on, scans = report.sweep.x if report.sweep else "prior", report.chosen_on, ev.scans.get(stem)
    validation = _variants(_role(_ok(ev.boards[chosen_on]), "sweep"), x)
    tested = _variants(_role(_ok(ev.boards[stem]), "sweep"), x)
    texts = []
    for key, rows in sorted(tested.items(), key=lambda kv: kv[1]["cell"].min()):  # by cell name
        best = rows.loc[rows["iou_final"].idxmax()]
        name = str(best["cell"]).removesuffix(f"_{x}={best['swept']}")
        if key not in validation:
            texts.append(f"{name}: not in {chosen_on}; best on test {x} {best['swept']} {best['iou_final']:.4f}")
            continue
        val = validation[key]
        pick = val.loc[val["iou_final"].idxmax()]["swept"]
        chosen = rows[rows["swept"] == pick]
        if chosen.empty:
            texts.append(f"{name}: {x} {pick} chosen, not run on test")
            continue
        mine = chosen.iloc[0]
        line = f"{name}: {x} {pick} chosen, {_iou_value(scans, mine)} on test"
        if best["cell"] == mine["cell"]:
            texts.append(line + ", the test's best too")
        elif scans is not None and best["cell"] in scans.counts and mine["cell"] in scans.counts:
            gain = _fmt(*scans.difference(best["cell"], mine["cell"]))
            texts.append(line + f"; best on test {x} {best['swept']}: {gain}")
        else:
            texts.append(line + f"; best on test {x} {best['swept']} {best['iou_final']:.4f} (no per-scan counts)")
    head = f"Fig. 4 on test ({stem}), the prior chosen on validation ({chosen_on}) per window variant: "
    return head + "; ".join(texts)


CLAIMS = {
    "state-of-the-art": ("(i) 4DMOS segments moving objects better than the state of the art", claim_state_of_the_art),
    "generalization": ("(ii) it generalizes to an unseen environment without re-training", claim_generalization),
    "receding-horizon": ("(iii) the receding horizon with the binary Bayes filter improves the segmentation",
                         claim_receding_bayes),
    "real-ranking": ("(iv) beyond the paper: Table I's ranking of the shipped methods holds on real scans",
                     claim_real_ranking),
    "successor": ("(v) beyond the paper: MapMOS, the authors' successor, segments moving objects better than 4DMOS",
                  claim_successor),
}


# Claims that read the suites of other claims too: (iv) compares the real ranking with Table I's.
RESTS_ON = {"real-ranking": ("state-of-the-art",)}


def check_claims(ev: Evidence) -> list[dict[str, Any]]:
    """One record per claim: ``claim``, ``verdict`` (holds / does not hold / inconclusive / not run),
    ``numbers``, ``source``."""
    return [{"claim": text, **check(ev)} for text, check in CLAIMS.values()]


def committed_lines(path: Path) -> dict[str, str]:
    """The table lines of an existing ``claims.md``, by the claim's text."""
    if not path.is_file():
        return {}
    lines = {}
    for line in path.read_text().splitlines():
        for text, _ in CLAIMS.values():
            if line.startswith(f"| {text} |"):
                lines[text] = line
    return lines


def write_claims(ev: Evidence, out: str | Path, method_note: str = "", keep: set[str] = frozenset()) -> Path:
    """``OUT/claims.md``; the claims named in ``keep`` (keys of :data:`CLAIMS`) keep their committed line
    (their evidence is not at hand), the others are judged on ``ev``."""
    out = Path(out)
    committed = committed_lines(out / "claims.md")
    lines = ["# The paper's claims on the synthetic benchmark", "",
             "Judged by `mos4d-bench leaderboard` on the test suites next to this file (final IoU_MOS). A claim holds",
             "only when the paired interval of every difference it rests on lies above zero; inconclusive otherwise.",
             *([method_note] if method_note else []), "",
             "| claim | verdict | numbers | table |", "|---|---|---|---|"]
    for key, (text, check) in CLAIMS.items():
        if key in keep and text in committed:
            lines.append(committed[text])
            continue
        c = {"claim": text, **check(ev)}
        table = f"[{c['source']}]({c['source']}.md)" if c["source"] in ev.boards else "-"
        lines.append(f"| {c['claim']} | **{c['verdict']}** | {c['numbers'].replace('|', '/')} | {table} |")
    path = out / "claims.md"
    out.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path
