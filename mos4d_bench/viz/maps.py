"""Pictures of cleaned maps: a map-scored suite's SA/DA/AA/HA bars, and one map seen from above."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from mos4d_bench.viz.plots import _save

SCORES = ("SA", "DA", "AA", "HA")
# The bird's-eye picture's colours, by a ground-truth point's kind (mos4d_bench.maps.units.KINDS), painted in
# this order: a pixel shows the last kind that falls in it, so the few wrong points are never hidden.
COLOURS = {0: (0.78, 0.78, 0.78), 1: (0.12, 0.35, 0.95), 2: (0.1, 0.65, 0.2), 3: (0.9, 0.1, 0.1)}
GROWN = (1, 2, 3)  # kinds drawn one pixel wider on each side (under every kind's own pixels), to be seen at all
SCORE_COLOURS = {"SA": "tab:blue", "DA": "tab:orange", "AA": "tab:green", "HA": "tab:red"}


def map_score_chart(board: pd.DataFrame, path: str | Path, title: str) -> Path | None:
    """SA, DA, AA and HA of every finished cell, with their intervals (``SA_lo``, ``SA_hi``, ...) as error bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    ok = board[board["status"] == "ok"] if "status" in board else board
    ok = ok[pd.to_numeric(ok.get("SA"), errors="coerce").notna()] if "SA" in ok else ok.iloc[:0]
    if ok.empty:
        return None
    fig, ax = plt.subplots(figsize=(max(5.0, 0.9 * len(ok) + 2), 3.8))
    width = 0.8 / len(SCORES)
    x = np.arange(len(ok))
    for i, name in enumerate(SCORES):
        value = pd.to_numeric(ok[name], errors="coerce").to_numpy(float)
        lo = pd.to_numeric(ok.get(f"{name}_lo", value), errors="coerce").to_numpy(float)
        hi = pd.to_numeric(ok.get(f"{name}_hi", value), errors="coerce").to_numpy(float)
        error = np.nan_to_num(np.vstack([value - lo, hi - value]).clip(min=0))
        bars = ax.bar(x + (i - 1.5) * width, np.nan_to_num(value), width=width, color=SCORE_COLOURS[name], yerr=error,
                      capsize=2, error_kw={"linewidth": 0.8})
        for bar, oracle in zip(bars, ok["oracle"] if "oracle" in ok else [False] * len(ok)):
            if oracle:
                bar.set_hatch("//")
    ax.set_xticks(list(x))
    ax.set_xticklabels([c + (" (oracle)" if o else "") for c, o in
                        zip(ok["cell"], ok["oracle"] if "oracle" in ok else [False] * len(ok))],
                       rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("percent")
    ax.set_ylim(0, 105)
    ax.set_title(title, fontsize=10)
    handles = [Patch(color=SCORE_COLOURS[n], label=n) for n in SCORES]
    handles.append(Patch(facecolor="white", edgecolor="black", hatch="//", label="oracle"))
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return _save(fig, path)


def _grow(mask: np.ndarray) -> np.ndarray:
    grown = mask.copy()
    grown[1:] |= mask[:-1]
    grown[:-1] |= mask[1:]
    grown[:, 1:] |= grown[:, :-1].copy()
    grown[:, :-1] |= grown[:, 1:].copy()
    return grown


def birds_eye(x: np.ndarray, y: np.ndarray, kind: np.ndarray, resolution: float, path_xy: np.ndarray,
              labels: dict[int, str], path: str | Path, title: str) -> Path | None:
    """One map from above: pixel ``(x, y)`` (in units of ``resolution`` m) of each ground-truth point kind,
    coloured by :data:`COLOURS` (``labels``: each kind's legend entry), and the sensor's path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    if not len(x):
        return None
    x0, y0 = int(x.min()) - 2, int(y.min()) - 2
    image = np.ones((int(y.max()) - y0 + 3, int(x.max()) - x0 + 3, 3))
    masks = {}
    for k in COLOURS:
        masks[k] = np.zeros(image.shape[:2], bool)
        masks[k][y[kind == k] - y0, x[kind == k] - x0] = True
    for k in GROWN:  # the widened rims first, then every kind's own pixels over them
        image[_grow(masks[k])] = COLOURS[k]
    for k, colour in COLOURS.items():
        image[masks[k]] = colour
    extent = (x0 * resolution, (x0 + image.shape[1]) * resolution, y0 * resolution, (y0 + image.shape[0]) * resolution)
    aspect = image.shape[0] / image.shape[1]
    fig, ax = plt.subplots(figsize=(12.5, min(12.0, max(3.5, 8.5 * aspect + 1.4))))
    ax.imshow(image, origin="lower", extent=extent, interpolation="nearest")
    if len(path_xy):
        ax.plot(path_xy[:, 0], path_xy[:, 1], color="black", linewidth=1.2, label="sensor path")
    ax.set_xlabel("x (m, world frame)")
    ax.set_ylabel("y (m)")
    ax.set_title(title, fontsize=10)
    handles = [Patch(color=COLOURS[k], label=labels.get(k, str(k))) for k in COLOURS]
    handles += [plt.Line2D([], [], color="black", linewidth=1.2, label="sensor path")] if len(path_xy) else []
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _save(fig, path)
