"""A run's cleaned static map and its scores (``mos4d-bench map``), and any sequence in DynamicMap's layout.

:func:`clean_run` reopens a ``run --export-predictions`` folder's sequence, accumulates its scans in the
world frame without the points the method labelled moving (final labels), writes the cleaned map and
the ground-truth map under DynamicMap_Benchmark's names (:mod:`mos4d_bench.maps.dynamicmap`) and
``map_metrics.json`` with SA, DA, AA, HA (:mod:`mos4d_bench.maps.metrics`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from mos4d_bench.datasets import Sequence
from mos4d_bench.maps.accumulate import Maps, accumulate
from mos4d_bench.maps.dynamicmap import GROUND_TRUTH, RAW_MAP, SCANS, export_scans, write_map_folder
from mos4d_bench.maps.io import write_cloud
from mos4d_bench.maps.metrics import DEFAULT_MATCH, map_scores, removed
from mos4d_bench.maps.runs import RunFolder, open_run
from mos4d_bench.results import write_json

METRICS = "map_metrics.json"
DEFINITION = ("KTH-RPL/DynamicMap_Benchmark: each ground-truth point is removed when no cleaned-map point lies "
              "within match_m (export_eval_pcd.cpp); SA = kept static / static, DA = removed dynamic / dynamic "
              "(percent), AA = sqrt(SA DA), HA = 2 SA DA / (SA + DA) (evaluate_all.py)")


def default_match(voxel: float | None) -> float:
    """0.05 m, DynamicMap's distance; with a voxel grid, half its side: a kept voxel has two centroids, of its
    labelled points (ground truth) and of the points the method kept (with unlabelled ones), a little apart."""
    return max(DEFAULT_MATCH, voxel / 2) if voxel else DEFAULT_MATCH


def _check(voxel: float | None, match: float | None, max_range: float | None) -> None:
    if voxel is not None and not voxel > 0:
        raise ValueError(f"--voxel must be > 0 (m), got {voxel}")
    if match is not None and not match > 0:
        raise ValueError(f"--match must be > 0 (m), got {match}")
    if max_range is not None and not max_range > 0:
        raise ValueError(f"--max-range must be > 0 (m), got {max_range}")


def score_maps(maps: Maps, match: float) -> tuple[dict[str, Any], Any]:
    """(scores and counts, per ground-truth point removed flags or None) of accumulated maps."""
    counts = {"n_cleaned_points": len(maps.cleaned), "n_accumulated_points": maps.n_accumulated,
              "n_dropped_as_moving": maps.n_dropped, "n_ignored_points": maps.n_ignored,
              "n_unlabeled_scans": maps.n_unlabeled_scans}
    if maps.ground_truth is None:
        return {"SA": None, "DA": None, "AA": None, "HA": None, "n_gt_points": 0, **counts,
                "note": "the sequence has no labels: no ground-truth map, no scores"}, None
    flags = removed(maps.ground_truth.xyz, maps.cleaned.xyz, match)
    return {**map_scores(maps.ground_truth.values, flags), "n_gt_points": len(maps.ground_truth), **counts}, flags


def clean_run(run: str | Path | RunFolder, out: str | Path, voxel: float | None = None, match: float | None = None,
              max_range: float | None = None, ply: bool = False, dynamicmap: bool = False,
              on_scan: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Write the cleaned and ground-truth maps of a run folder and ``out/map_metrics.json``; returns the metrics.

    Args:
        run: a ``mos4d-bench run ... --export-predictions`` folder (or a suite's ``seq_*`` folder), or it opened.
        out: the output folder (a DynamicMap_Benchmark sequence folder, with ``dynamicmap`` a complete one).
        voxel: downsample both maps with a voxel grid of this side (m), as DynamicMap's ``extract_gtcloud``
            can (its benchmark tables do not); None keeps every point.
        match: a ground-truth point is kept when a cleaned-map point lies this close (m); default
            :func:`default_match`.
        max_range: only points closer to the sensor go into the maps (m; DynamicMap's KITTI data: 50).
        ply: also write ``.ply`` copies of the maps.
        dynamicmap: also write the scans as ``out/pcd/NNNNNN.pcd`` (and ``raw_map.pcd``), so DynamicMap's
            own methods run on the same data.
    """
    _check(voxel, match, max_range)
    folder = run if isinstance(run, RunFolder) else open_run(run)
    match = default_match(voxel) if match is None else float(match)
    limit = float("inf") if max_range is None else float(max_range)
    maps = accumulate(folder.sequence, folder.moving, voxel=voxel, max_range=limit, on_scan=on_scan)
    scores, flags = score_maps(maps, match)
    out = Path(out)
    files = write_map_folder(out, folder.method, maps.cleaned, maps.ground_truth, flags, ply=ply)
    if dynamicmap:
        files.update(_write_scans(folder.sequence, out, limit, voxel, ply))
    metrics = {**scores, "match_m": match, "voxel_m": voxel, "max_range_m": max_range, "definition": DEFINITION,
               "method": folder.summary.get("method"), "dataset": folder.summary.get("dataset"),
               "run": str(folder.path.resolve()), "files": files}
    write_json(out / METRICS, metrics)
    return metrics


def _write_scans(seq: Sequence, out: Path, max_range: float, voxel: float | None, ply: bool) -> dict[str, str]:
    export_scans(seq, out, max_range)
    raw = accumulate(seq, None, voxel=voxel, max_range=max_range).cleaned
    write_cloud(out / RAW_MAP, raw.xyz, raw.values, ply=ply)
    return {"scans": SCANS + "/", "raw_map": RAW_MAP}


def export_sequence(seq: Sequence, out: str | Path, max_range: float | None = None, voxel: float | None = None,
                    ply: bool = False, on_scan: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Write ``seq`` as a DynamicMap_Benchmark folder: ``pcd/``, ``raw_map.pcd`` and (labelled) ``gt_cloud.pcd``.

    Returns what ``out/export.json`` records: the files, point counts and the sequence's provenance.
    """
    _check(voxel, None, max_range)
    limit = float("inf") if max_range is None else float(max_range)
    out = Path(out)
    export_scans(seq, out, limit, on_scan=on_scan)
    maps = accumulate(seq, None, voxel=voxel, max_range=limit)
    write_cloud(out / RAW_MAP, maps.cleaned.xyz, maps.cleaned.values, ply=ply)
    files = {"scans": SCANS + "/", "raw_map": RAW_MAP}
    if maps.ground_truth is not None:
        write_cloud(out / GROUND_TRUTH, maps.ground_truth.xyz, maps.ground_truth.values, ply=ply)
        files["ground_truth_map"] = GROUND_TRUTH
    record = {"files": files, "n_scans": len(seq), "n_raw_points": len(maps.cleaned),
              "n_gt_points": 0 if maps.ground_truth is None else len(maps.ground_truth),
              "n_ignored_points": maps.n_ignored, "voxel_m": voxel, "max_range_m": max_range,
              "dataset": seq.provenance}
    write_json(out / "export.json", record)
    return record
