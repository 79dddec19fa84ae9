#!/usr/bin/env python3
"""Write docs/realism/README.md, its plots and docs/realism.md's realism table from measured summaries.

Each world is measured once by the realism command into its own folder (the commands are in
:data:`WORLDS` and in the page this writes); this script only puts the saved summaries side
by side with SemanticKITTI's published statistics, so no number here is typed by hand:

    python docs/realism/update.py
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from mos4d_bench.realism import Column, published_summary
from mos4d_bench.realism.plots import write_all
from mos4d_bench.realism.table import markdown, table

HERE = Path(__file__).resolve().parent
SUMMARY = HERE.parent / "realism.md"  # the synthetic world's page, with the short table
SEQUENCES = "00,01,02,03,08,11,12"
# (folder, column title, the command that measured it)
WORLDS = [
    ("w3-default", "synthetic w3 (before)",
     f"mos4d-bench realism W3_ROOT -s {SEQUENCES} --title 'synthetic w3 (before)' --out docs/realism/w3-default"
     "  # W3_ROOT: the default preset simulated by world version 3 (commit 7f37c87)"),
    ("w4-default", "synthetic w4 default",
     f"mos4d-bench realism default -f synthetic -s {SEQUENCES} --title 'synthetic w4 default' "
     "--out docs/realism/w4-default"),
    ("w4-kitti-like", "synthetic w4 kitti-like",
     f"mos4d-bench simulate KL --traffic kitti-like --sequences {SEQUENCES} --scans 100 --seed 0 --azimuth 0 && "
     f"mos4d-bench realism KL -s {SEQUENCES} --title 'synthetic w4 kitti-like' --out docs/realism/w4-kitti-like"),
]
# docs/realism.md keeps the calibrated figures and the traffic; the full table is on docs/realism/README.md.
SUMMARY_ROWS = ("moving points per scan", "movers per scan", "mover speed median (m/s)", "ego speed mean (m/s)",
               "ground roughness: height spread in 1 m cells, median")


def columns() -> list[Column]:
    out = [Column("SemanticKITTI (published)", published_summary(), published=True)]
    for folder, title, _ in WORLDS:
        saved = json.loads((HERE / folder / "realism.json").read_text())
        out.append(Column(title, saved[title]))
    return out


def short_table(cols: list[Column]) -> str:
    header, rows = table(cols)
    keep = [r for r in rows if r[-1] or r[0] in SUMMARY_ROWS]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in keep]) + "\n"


def main() -> None:
    cols = columns()
    plots = write_all(cols, HERE)
    commands = "\n".join(f"    {cmd}" for _, _, cmd in WORLDS)
    page = ("# Realism: the synthetic world against SemanticKITTI\n\n"
            "Written by `docs/realism/update.py` from the summaries the realism command saved "
            "(sequences " + SEQUENCES + " of each world, 100 scans each). Marks: ✓ / ✗ whether a calibrated "
            "figure is within the target column's tolerance of the published value ([source] after each "
            "published number; targets marked *kitti-like traffic* apply to that preset only). Measured by:\n\n"
            f"{commands}\n\n" + "".join(f"![{p.stem}]({p.name})\n" for p in plots) + "\n" + markdown(cols))
    (HERE / "README.md").write_text(page)
    text = SUMMARY.read_text()
    block = "<!-- realism:begin (written by docs/realism/update.py) -->\n" + short_table(cols) + "<!-- realism:end -->"
    new, n = re.subn(r"<!-- realism:begin.*?<!-- realism:end -->", lambda _: block, text, flags=re.S)
    if n != 1:
        raise SystemExit(f"{SUMMARY}: expected one realism:begin/end block, found {n}")
    SUMMARY.write_text(new)
    print(f"wrote {HERE / 'README.md'}, {', '.join(p.name for p in plots)} and the table in {SUMMARY}")


if __name__ == "__main__":
    main()
