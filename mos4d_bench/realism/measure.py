"""Realism statistics of any sequence of scans, accumulated scan by scan in fixed-size histograms.

Everything is computed from what a SemanticKITTI-layout folder holds (points, remission,
labels with instance ids, poses, timestamps), so real data and the synthetic world go
through the same code. Parts that need labels, instance ids or remission are ``None``
("not available") when the data lacks them. Quantiles come from fine histograms (1 cm
of height, 0.005 of remission, 0.02 deg of elevation), so memory stays constant.

Example:
    >>> import numpy as np
    >>> from mos4d_bench.types import Scan
    >>> acc = RealismAccumulator()
    >>> pts = np.array([[3.0, 0, -1.7], [12.0, 0, -1.7], [15.0, 2, 1.0]], np.float32)
    >>> acc.add(Scan(0, 0.0, pts, np.eye(4), remission=np.array([0.3, 0.3, 0.5], np.float32)))
    >>> s = acc.summary()
    >>> s["points_per_scan"]["mean"], s["range"]["share"]["0-5"], s["classes"]
    (3.0, 0.3333, None)
"""

from __future__ import annotations

import numpy as np

from mos4d_bench.labels import GROUND_IDS, MOS_ONLY_IDS, N_IDS, UNLABELED_IDS, folded, name

# MOS_ONLY_IDS: LiDAR-MOS's label files (and converters that follow them) hold only 9 static and 251
# moving, no semantic class, so a class mix, the ground and per-class remission are not available from them.


class Histogram:
    """Counts of values in ``n`` equal bins over [lo, hi); values outside land in the end bins."""

    def __init__(self, lo: float, hi: float, step: float) -> None:
        self.lo, self.step = lo, step
        self.counts = np.zeros(int(round((hi - lo) / step)), np.int64)

    def add(self, values: np.ndarray) -> None:
        if len(values):
            idx = np.clip(((values - self.lo) / self.step).astype(np.int64), 0, len(self.counts) - 1)
            self.counts += np.bincount(idx, minlength=len(self.counts))

    @property
    def total(self) -> int:
        return int(self.counts.sum())

    def quantile(self, q: float) -> float | None:
        """The q-quantile, interpolated within its bin; None when empty."""
        if not self.total:
            return None
        cum = np.cumsum(self.counts) / self.total
        i = int(np.searchsorted(cum, q))
        below = cum[i - 1] if i else 0.0
        frac = (q - below) / max(cum[i] - below, 1e-12)
        return float(self.lo + (i + frac) * self.step)

    def coarse(self, factor: int) -> list[int]:
        """Counts summed over ``factor`` neighbouring bins (what the JSON keeps for plots)."""
        n = len(self.counts) // factor * factor
        return self.counts[:n].reshape(-1, factor).sum(1).tolist()


RANGE_BINS = ((0, 5), (5, 10), (10, 20), (20, 30), (30, 50), (50, 80), (80, np.inf))
STOP_SPEED = 0.2  # m/s: below this the ego stands (pose jitter of real GNSS/INS poses stays under it)
SLOW_SPEED = 1.5  # m/s: "slow movers", the hard case for MOS
CELL = 1.0  # m: ground-roughness cells
ROUGHNESS_RANGE = 30.0  # m: ground cells nearer than this (far cells hold too few points)


def _r(value: float | None, digits: int = 4) -> float | None:
    return None if value is None else round(float(value), digits)


class RealismAccumulator:
    """Accumulates the realism statistics of scans; :meth:`summary` turns them into a plain dict."""

    def __init__(self) -> None:
        self.points: list[int] = []
        self.range = Histogram(0.0, 150.0, 0.5)
        self.height = Histogram(-6.0, 14.0, 0.01)
        self.elevation = Histogram(-35.0, 25.0, 0.02)
        self.elevation_far = Histogram(-35.0, 25.0, 0.02)
        self.elevation_minmax = [np.inf, -np.inf]
        self.elevation_scan_max: list[float] = []
        self.remission: Histogram | None = None
        self.remission_above_one = 0
        self.remission_by_class: dict[int, Histogram] = {}
        self.class_counts: np.ndarray | None = None
        self.ground_height = Histogram(-6.0, 14.0, 0.01)
        self.ground_cell_std = Histogram(0.0, 1.0, 0.002)
        self.labelled = self.moving = 0
        self.labels_seen = False
        self.movers: list[int] | None = None
        self.instance_ids_seen = False  # labels without instance ids (all 0) cannot count movers
        self.moving_points: list[int] = []
        self.mover_speeds: list[float] = []
        self.speed_source: str | None = None
        self._last_centroids: dict[int, tuple[float, np.ndarray]] = {}
        self.poses: list[np.ndarray] = []
        self.times: list[float] = []
        self._breaks: set[int] = set()

    def new_sequence(self) -> None:
        """Mark a sequence boundary: no ego motion or mover speed is measured across it."""
        self._breaks.add(len(self.poses))
        self._last_centroids = {}

    def add(self, scan) -> None:
        """Add one :class:`~mos4d_bench.types.Scan`."""
        p = np.asarray(scan.points, np.float32)
        self.points.append(len(p))
        self.poses.append(np.asarray(scan.pose, np.float64))
        self.times.append(float(scan.timestamp))
        horiz = np.hypot(p[:, 0], p[:, 1])
        rng = np.sqrt(horiz**2 + p[:, 2] ** 2)
        self.range.add(rng)
        self.height.add(p[:, 2])
        elev = np.degrees(np.arctan2(p[:, 2], horiz))
        self.elevation.add(elev)
        self.elevation_far.add(elev[rng > 30.0])
        if len(elev):
            self.elevation_minmax = [min(self.elevation_minmax[0], float(elev.min())),
                                     max(self.elevation_minmax[1], float(elev.max()))]
            self.elevation_scan_max.append(float(elev.max()))
        if scan.remission is not None:
            if self.remission is None:
                self.remission = Histogram(0.0, 1.0, 0.005)
            self.remission.add(scan.remission)
            self.remission_above_one += int((scan.remission > 1.0).sum())
        if scan.semantic is not None:
            self._add_semantic(scan, p, horiz)
        if scan.labels is not None:
            self._add_moving(scan, p)

    def _add_semantic(self, scan, p: np.ndarray, horiz: np.ndarray) -> None:
        sem = np.minimum(scan.semantic.astype(np.int64), N_IDS)
        counts = np.bincount(sem, minlength=N_IDS + 1)
        self.class_counts = counts if self.class_counts is None else self.class_counts + counts
        if scan.remission is not None:
            for sid in np.flatnonzero(counts):
                key = folded(sid)
                hist = self.remission_by_class.setdefault(key, Histogram(0.0, 1.0, 0.005))
                hist.add(scan.remission[sem == sid])
        ground = np.isin(sem, GROUND_IDS)
        self.ground_height.add(p[ground, 2])
        near = ground & (horiz < ROUGHNESS_RANGE)
        if near.sum() >= 5:
            g = p[near]
            cells = np.floor(g[:, :2] / CELL).astype(np.int64)
            _, inv, n = np.unique(cells[:, 0] * 100_003 + cells[:, 1], return_inverse=True, return_counts=True)
            z = g[:, 2].astype(np.float64)
            mean = np.bincount(inv, z) / n
            var = np.bincount(inv, z * z) / n - mean**2
            self.ground_cell_std.add(np.sqrt(np.maximum(var[n >= 5], 0.0)))

    def _add_moving(self, scan, p: np.ndarray) -> None:
        self.labels_seen = True
        labels = scan.labels
        moving = labels == 1
        self.labelled += int((labels >= 0).sum())
        self.moving += int(moving.sum())
        self.moving_points.append(int(moving.sum()))
        if scan.instance is None:
            return
        inst = scan.instance[moving]
        ids = np.unique(inst[inst > 0])
        self.instance_ids_seen |= bool(len(ids))
        self.movers = (self.movers or []) + [len(ids)]
        speed = scan.extras.get("speed") if scan.extras else None
        if speed is not None:
            self.speed_source = "simulator ground truth (extras speed)"
            sp = speed[moving]
            self.mover_speeds.extend(float(np.median(sp[inst == i])) for i in ids)
            return
        # No speeds in the data: the world-frame motion of each moving instance's centroid.
        self.speed_source = "instance centroids between consecutive scans"
        pts = p[moving]
        seen = {}
        for i in ids:
            c = pts[inst == i].mean(0)
            cw = scan.pose[:3, :3] @ c + scan.pose[:3, 3]
            seen[int(i)] = (float(scan.timestamp), cw)
            last = self._last_centroids.get(int(i))
            if last is not None and 0.0 < scan.timestamp - last[0] <= 0.35:
                self.mover_speeds.append(float(np.linalg.norm(cw - last[1]) / (scan.timestamp - last[0])))
        self._last_centroids = seen

    # ------------------------------------------------------------------ summary

    def summary(self) -> dict:
        """A plain dict (JSON-ready) of every statistic; ``None`` where the data cannot tell."""
        pts = np.array(self.points or [0])
        total = max(self.range.total, 1)
        edges = np.arange(len(self.range.counts) + 1) * self.range.step
        share = {}
        for lo, hi in RANGE_BINS:
            sel = (edges[:-1] >= lo) & (edges[:-1] < hi)
            share[f"{lo}-{hi}" if np.isfinite(hi) else f">{lo}"] = _r(self.range.counts[sel].sum() / total)
        out = {
            "scans": len(self.points),
            "points_per_scan": {"mean": round(float(pts.mean()), 1), "median": float(np.median(pts)),
                                "min": int(pts.min()), "max": int(pts.max())},
            "range": {"share": share, "median": _r(self.range.quantile(0.5), 2)},
            "height": {f"p{int(q * 100):02d}": _r(self.height.quantile(q), 3) for q in (0.05, 0.25, 0.5, 0.75, 0.95)},
            "elevation": {"min": _r(self.elevation_minmax[0], 2), "max": _r(self.elevation_minmax[1], 2),
                          "p001": _r(self.elevation.quantile(0.001), 2), "p999": _r(self.elevation.quantile(0.999), 2),
                          "scan_max_median": _r(np.median(self.elevation_scan_max), 2) if self.elevation_scan_max
                          else None,
                          "far_min": _r(self.elevation_far.quantile(0.0005), 2),
                          "far_max": _r(self.elevation_far.quantile(0.9995), 2)},
            "remission": self._remission(),
            "classes": self._classes(),
            "ground": self._ground(),
            "moving": self._moving(),
            "ego": self._ego(),
            "histograms": self._histograms(),
        }
        return out

    def _remission(self) -> dict | None:
        if self.remission is None:
            return None
        out = {f"p{int(q * 100)}": _r(self.remission.quantile(q), 3) for q in (0.25, 0.5, 0.75)}
        out["above_one_share"] = _r(self.remission_above_one / max(self.remission.total, 1))
        total = sum(h.total for h in self.remission_by_class.values())
        by_class = {}
        for key, h in sorted(self.remission_by_class.items(), key=lambda kv: -kv[1].total):
            if key in UNLABELED_IDS or h.total < 0.005 * total:
                continue
            by_class[name(key)] = {f"p{int(q * 100)}": _r(h.quantile(q), 3) for q in (0.25, 0.5, 0.75)}
        out["by_class"] = (by_class or None) if self.semantic_classes else None
        return out

    @property
    def semantic_classes(self) -> bool:
        """The labels name semantic classes (not only LiDAR-MOS's 9 static / 251 moving)."""
        return self.class_counts is not None and not set(np.flatnonzero(self.class_counts)) <= MOS_ONLY_IDS

    def _classes(self) -> dict | None:
        if not self.semantic_classes:
            return None
        counts = self.class_counts.copy()
        labelled = counts.sum() - counts[list(UNLABELED_IDS)].sum()
        if labelled <= 0:
            return None
        raw = {name(i) if i < N_IDS else "other id": _r(counts[i] / labelled, 5)
               for i in np.argsort(-counts) if counts[i] and i not in UNLABELED_IDS}
        fold: dict[str, float] = {}
        for i in np.flatnonzero(counts):
            if i not in UNLABELED_IDS:
                key = name(folded(i)) if i < N_IDS else "other id"
                fold[key] = fold.get(key, 0.0) + counts[i] / labelled
        return {"shares": raw, "folded": {k: _r(v, 5) for k, v in sorted(fold.items(), key=lambda kv: -kv[1])},
                "unlabelled_share": _r(counts[list(UNLABELED_IDS)].sum() / counts.sum(), 5)}

    def _ground(self) -> dict | None:
        if not self.semantic_classes or not self.ground_height.total:
            return None
        return {"p05": _r(self.ground_height.quantile(0.05), 3), "p50": _r(self.ground_height.quantile(0.5), 3),
                "p95": _r(self.ground_height.quantile(0.95), 3),
                "cell_std_median": _r(self.ground_cell_std.quantile(0.5), 4),
                "cell_std_p90": _r(self.ground_cell_std.quantile(0.9), 4)}

    def _moving(self) -> dict | None:
        if not self.labels_seen:
            return None
        # Moving points that carry no instance id (labels written without them): movers are not countable.
        movers = self.movers if self.movers is not None and (self.instance_ids_seen or not self.moving) else None
        out = {"share_of_labelled": _r(self.moving / self.labelled, 5) if self.labelled else None,
               "points_per_scan": round(float(np.mean(self.moving_points)), 1),
               "movers_per_scan": round(float(np.mean(movers)), 2) if movers is not None else None,
               "scans_with_movers": _r(np.mean(np.array(movers) > 0), 3) if movers is not None else None,
               "speed": None}
        if self.mover_speeds:
            s = np.array(self.mover_speeds)
            out["speed"] = {"p25": _r(np.quantile(s, 0.25), 2), "p50": _r(np.quantile(s, 0.5), 2),
                            "p75": _r(np.quantile(s, 0.75), 2), "slow_share": _r((s < SLOW_SPEED).mean(), 3),
                            "source": self.speed_source}
        return out

    def _ego(self) -> dict | None:
        if len(self.poses) < 2:
            return None
        xyz = np.array([p[:3, 3] for p in self.poses])
        dt = np.diff(np.array(self.times))
        ok = dt > 0
        if not ok.any():
            return None
        ok[[i - 1 for i in self._breaks if 0 < i < len(self.poses)]] = False
        if not ok.any():
            return None
        v = np.linalg.norm(np.diff(xyz, axis=0), axis=1)[ok] / dt[ok]
        return {"speed_mean": _r(v.mean(), 2), "speed_median": _r(np.median(v), 2),
                "speed_p90": _r(np.quantile(v, 0.9), 2), "speed_max": _r(v.max(), 2),
                "stop_share": _r((v < STOP_SPEED).mean(), 3)}

    def _histograms(self) -> dict:
        """Coarse histograms for the plots: range 1 m, height 5 cm, elevation 0.1 deg, remission 0.02."""
        out = {"range": {"lo": 0.0, "step": 1.0, "counts": self.range.coarse(2)},
               "height": {"lo": -6.0, "step": 0.05, "counts": self.height.coarse(5)},
               "elevation": {"lo": -35.0, "step": 0.1, "counts": self.elevation.coarse(5)}}
        if self.remission is not None:
            out["remission"] = {"lo": 0.0, "step": 0.02, "counts": self.remission.coarse(4)}
            total = sum(h.total for h in self.remission_by_class.values())
            out["remission_by_class"] = {name(k): h.coarse(4) for k, h in self.remission_by_class.items()
                                         if k not in UNLABELED_IDS and h.total >= 0.02 * total}
        return out


def measure(sequences) -> dict:
    """Read every scan of one or more sequences once and summarise them together."""
    acc = RealismAccumulator()
    for seq in sequences:
        acc.new_sequence()
        for scan in seq:
            acc.add(scan)
    return acc.summary()
