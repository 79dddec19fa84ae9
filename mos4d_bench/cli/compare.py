"""``compare``: two runs (or suite cells) side by side on the same scans, with the paired interval of their difference.

Both runs' per-scan counts (:func:`mos4d_bench.results.per_scan`) go through the *same*
circular block bootstrap resamples (:mod:`mos4d_bench.scoring.bootstrap`), so the interval of
IoU_A - IoU_B leaves out what the scans have in common. Runs scored on different scans (other
sequences, frames, point counts or evaluation range) are refused: their IoUs are not paired.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import typer
from rich.console import Console
from rich.table import Table

from mos4d_bench.cli.app import app
from mos4d_bench.cli.common import user_errors
from mos4d_bench.results import per_scan, read_json, scan_mismatch, sequence_lengths, write_json
from mos4d_bench.run_census import run_census
from mos4d_bench.scoring.bootstrap import (
    BLOCK,
    RESAMPLES,
    Bootstrap,
    interval,
    paired_difference,
    resample_weights,
    verdict,
)


def describe_run(path: Path) -> dict[str, Any]:
    """What a run folder says about itself (its ``summary.json``; a cell's sums when it is a cell)."""
    summary = read_json(path / "summary.json") if (path / "summary.json").is_file() else {}
    method = summary.get("method") or {}
    label = method.get("spec") or method.get("name") or path.name
    if (summary.get("cell") or {}).get("id"):
        label = summary["cell"]["id"]
    return {"path": str(path), "label": label, "params": method.get("params"), "evaluation": summary.get("evaluation")}


def _modes(table: pd.DataFrame) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """mode -> (TP, TP + FP + FN) per scan."""
    out = {}
    for mode in ("final", "online"):
        tp = table[f"tp_{mode}"].to_numpy(np.int64)
        out[mode] = (tp, tp + table[f"fp_{mode}"].to_numpy(np.int64) + table[f"fn_{mode}"].to_numpy(np.int64))
    return out


FP_COLUMNS = {"final": "fp_static_share", "online": "fp_static_share_online"}


def _fp_modes(path: Path, table: pd.DataFrame) -> dict[str, tuple[np.ndarray, np.ndarray]] | None:
    """mode -> (FP, static points) per scan, from the run's label census; None for a run without one."""
    census = run_census(path)
    if census is None:
        return None
    joined = table.merge(census, on=["sequence", "scan_index"], how="left")
    if joined["n_static"].isna().any():
        return None
    static = joined["n_static"].to_numpy(np.int64)
    return {m: (joined[f"fp_{m}"].to_numpy(np.int64), static) for m in ("final", "online")}


def _ratio(num: int, den: int) -> float:
    return num / den if den else float("nan")


def compare_runs(a: Path, b: Path, boot: Bootstrap) -> dict[str, Any]:
    """Every figure ``compare`` prints; raises ValueError when the runs were not scored on the same scans."""
    runs = [describe_run(a), describe_run(b)]
    tables = [per_scan(a), per_scan(b)]
    why = scan_mismatch(*tables)
    ranges = [run["evaluation"] for run in runs]
    if why is None and all(ranges) and ranges[0] != ranges[1]:
        why = f"evaluation ranges differ ({ranges[0]} vs {ranges[1]})"
    if why is not None:
        raise ValueError(f"{a} and {b} were not scored on the same scans: {why}")
    weights = resample_weights(sequence_lengths(tables[0]), boot.block, boot.resamples, boot.seed)
    modes = [_modes(t) for t in tables]
    for run, table, mode in zip(runs, tables, modes):
        for name, (tp, union) in mode.items():
            point, lo, hi = interval(tp, union, weights, boot.level)
            run[f"iou_{name}"], run[f"iou_{name}_ci"] = point, [lo, hi]
        tp, fp, fn = (int(table[f"{k}_final"].sum()) for k in ("tp", "fp", "fn"))
        run["precision"], run["recall"] = _ratio(tp, tp + fp), _ratio(tp, tp + fn)
        latency = table["latency_ms"].dropna()
        run["latency_ms_p50"] = float(latency.median()) if len(latency) else None
        run["latency_ms_p99"] = float(np.percentile(latency, 99)) if len(latency) else None
    differences = {}
    for name in ("final", "online"):
        point, lo, hi = paired_difference(modes[0][name], modes[1][name], weights, boot.level)
        differences[f"iou_{name}"] = {"difference": point, "ci": [lo, hi], "claim": "A > B", "verdict": verdict(lo, hi)}
    shares = [_fp_modes(path, table) for path, table in zip((a, b), tables)]
    if all(s is not None for s in shares):
        for name, column in FP_COLUMNS.items():
            for run, share in zip(runs, shares):
                point, lo, hi = interval(*share[name], weights, boot.level)
                run[column], run[f"{column}_ci"] = point, [lo, hi]
            point, lo, hi = paired_difference(shares[0][name], shares[1][name], weights, boot.level)
            # Fewer false alarms is better: the claim is A < B, so it holds when the interval lies below 0.
            differences[column] = {"difference": point, "ci": [lo, hi], "claim": "A < B", "verdict": verdict(-hi, -lo)}
    lengths = dict(zip(dict.fromkeys(tables[0]["sequence"]), sequence_lengths(tables[0])))
    short = {name: n for name, n in lengths.items() if n < 2 * boot.block}
    note = (f"sequences {', '.join(f'{k} ({v} scans)' for k, v in short.items())} hold fewer than two blocks of "
            f"{boot.block} scans: resamples of them barely vary, so the intervals are too narrow; "
            "pass a smaller --block") if short else None
    return {"a": runs[0], "b": runs[1], "difference": differences, "bootstrap": boot.describe(), "note": note,
            "n_scans": len(tables[0]), "sequences": list(lengths), "tables": tables}


def _text(value: Any, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    return f"{value:.{digits}f}" if isinstance(value, float) else str(value)


def comparison_table(result: dict[str, Any]) -> Table:
    a, b, diff = result["a"], result["b"], result["difference"]
    table = Table(title=f"A = {a['label']} ({a['path']})\nB = {b['label']} ({b['path']})", title_justify="left")
    for column in ("", "A", "B", "A - B (paired)"):
        table.add_column(column, justify="left" if not column else "right")
    for name in ("iou_final", "iou_online", *FP_COLUMNS.values()):
        if name not in diff:  # a run made before runs counted their labels: no fp_static_share
            continue
        d = diff[name]
        table.add_row(name, f"{_text(a[name])} [{_text(a[name + '_ci'][0])}, {_text(a[name + '_ci'][1])}]",
                      f"{_text(b[name])} [{_text(b[name + '_ci'][0])}, {_text(b[name + '_ci'][1])}]",
                      f"{d['difference']:+.4f} [{d['ci'][0]:+.4f}, {d['ci'][1]:+.4f}]; {d['claim']} {d['verdict']}")
    for name, digits in (("precision", 4), ("recall", 4), ("latency_ms_p50", 1), ("latency_ms_p99", 1)):
        table.add_row(name, _text(a[name], digits), _text(b[name], digits), "")
    return table


@app.command()
@user_errors
def compare(
    run_a: Path = typer.Argument(..., help="A run folder (summary.json + per_scan.csv) or a suite cell (CELL/seq_*/)."),
    run_b: Path = typer.Argument(..., help="Another, scored on the same scans."),
    out: Path | None = typer.Option(None, "--out", "-o", help="Folder for compare.json and per_scan_iou.png "
                                    "(default: compare_A_vs_B beside RUN_A)."),
    block: int = typer.Option(BLOCK, help="Bootstrap block length (consecutive scans)."),
    resamples: int = typer.Option(RESAMPLES, help="Bootstrap resamples."),
    seed: int = typer.Option(0, help="Seed of the bootstrap resamples."),
) -> None:
    """Two runs side by side: IoU_MOS with 95% intervals, the paired difference A - B, precision, recall, latency."""
    from mos4d_bench.viz.run_plots import per_scan_iou_png

    for path in (run_a, run_b):
        if not path.is_dir():
            raise FileNotFoundError(f"{path}: no such run folder")
    if block < 1 or resamples < 1:
        raise ValueError(f"--block and --resamples must be at least 1, got {block} and {resamples}")
    result = compare_runs(run_a, run_b, Bootstrap(block=block, resamples=resamples, seed=seed))
    tables = result.pop("tables")
    out = out or run_a.resolve().parent / f"compare_{run_a.resolve().name}_vs_{run_b.resolve().name}"
    d = result["difference"]["iou_final"]
    title = (f"A = {result['a']['label']}, B = {result['b']['label']}: "
             f"final IoU_MOS {result['a']['iou_final']:.4f} vs {result['b']['iou_final']:.4f}, "
             f"A - B {d['difference']:+.4f}, 95% [{d['ci'][0]:+.4f}, {d['ci'][1]:+.4f}]")
    figure = per_scan_iou_png({f"A {result['a']['label']}": tables[0], f"B {result['b']['label']}": tables[1]},
                              out / "per_scan_iou.png", title)
    result["figure"] = str(figure)
    write_json(out / "compare.json", result)
    console = Console(width=max(120, Console().width))  # the table's rows are long; never wrap them
    console.print(comparison_table(result))
    console.print(f"{result['n_scans']} scans of sequences {', '.join(result['sequences'])}; {result['bootstrap']}")
    if result["note"]:
        console.print(f"note: {result['note']}")
    console.print(f"wrote {out / 'compare.json'} and {figure}")

