"""SemanticKITTI's published statistics (a versioned data file shipped with the package) as a report column.

The file, ``mos4d_bench/data/semantickitti_published_v1.json``, holds each number with its
source. :func:`published_summary` lays it out like :func:`~mos4d_bench.realism.measure.measure`'s
summary, so the table compares them key by key; keys the file has no number for stay ``None``
and print as "not published".

Example:
    >>> ref = published_summary()
    >>> round(ref["moving"]["share_of_labelled"], 4), ref["sources"]["moving.share_of_labelled"]
    (0.0024, 'content')
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources

from mos4d_bench.labels import UNLABELED_IDS, folded, name

PUBLISHED = {"semantickitti-published": "semantickitti_published_v1.json"}


@cache
def load_published(key: str = "semantickitti-published") -> dict:
    """The raw data file as a dict."""
    try:
        filename = PUBLISHED[key]
    except KeyError:
        raise ValueError(f"unknown published reference {key!r}; known: {', '.join(PUBLISHED)}") from None
    return json.loads(resources.files("mos4d_bench").joinpath("data", filename).read_text())


def content_shares(data: dict) -> tuple[dict[str, float], dict[str, float], float]:
    """(shares of labelled points per raw id name, folded shares, moving share) from the content table."""
    ratio = {int(k): float(v) for k, v in data["content"]["ratio_of_all_points"].items()}
    labelled = sum(v for k, v in ratio.items() if k not in UNLABELED_IDS)
    ordered = sorted(ratio.items(), key=lambda kv: -kv[1])
    raw = {name(k): v / labelled for k, v in ordered if k not in UNLABELED_IDS and v}
    fold: dict[str, float] = {}
    for k, v in ratio.items():
        if k not in UNLABELED_IDS and v:
            fold[name(folded(k))] = fold.get(name(folded(k)), 0.0) + v / labelled
    fold = dict(sorted(fold.items(), key=lambda kv: -kv[1]))
    moving = sum(v for k, v in ratio.items() if k > 250) / labelled
    return raw, fold, moving


def published_summary(key: str = "semantickitti-published") -> dict:
    """The reference laid out like a measured summary, with ``sources``: metric path -> source key."""
    data = load_published(key)
    raw, fold, moving = content_shares(data)
    sample = data["sample_4scan"]
    sensor = data["sensor"]
    out = {
        "scans": None,
        "points_per_scan": {"mean": float(data["points_per_scan"]["approx"]), "median": None, "min": None, "max": None},
        "range": {"share": dict.fromkeys(("0-5", "5-10", "10-20", "20-30", "30-50", "50-80", ">80")), "median": None},
        "height": {"p05": None, "p25": None, "p50": None, "p75": None, "p95": None},
        # The sample's highest elevation over 4 scans: compared with the median of per-scan maxima.
        "elevation": {"min": sensor["field_of_view_deg"]["bottom"], "max": None, "p001": None, "p999": None,
                      "scan_max_median": sample["elevation_max_deg"], "far_min": None,
                      "far_max": sensor["field_of_view_deg"]["top"]},
        "remission": {**sample["remission"], "above_one_share": None, "by_class": None},
        "classes": {"shares": raw, "folded": fold, "unlabelled_share": None},
        "ground": None,
        "moving": {"share_of_labelled": moving, "points_per_scan": None, "movers_per_scan": None,
                   "scans_with_movers": None, "speed": None},
        "ego": None,
    }
    out["range"]["share"].update(sample["range_share"])
    out["height"].update(sample["height_m"])
    fov = sensor["field_of_view_deg"]["source"]
    sources = {"points_per_scan.mean": data["points_per_scan"]["source"], "elevation.min": fov,
               "elevation.far_max": fov, "elevation.scan_max_median": sample["source"],
               "classes.shares": data["content"]["source"], "classes.folded": data["content"]["source"],
               "moving.share_of_labelled": data["content"]["source"]}
    for k in sample["range_share"]:
        sources[f"range.share.{k}"] = sample["source"]
    for k in sample["height_m"]:
        sources[f"height.{k}"] = sample["source"]
    for k in sample["remission"]:
        sources[f"remission.{k}"] = sample["source"]
    out["sources"] = sources
    out["source_text"] = data["sources"]
    out["not_published"] = data["not_published"]
    out["name"] = data["name"]
    out["version"] = data["version"]
    return out
