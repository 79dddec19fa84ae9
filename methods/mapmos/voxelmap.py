"""MapMOS' two voxel maps, in numpy: the local map of past points and the volumetric belief.

Both follow the ``VoxelHashMap`` of MapMOS (``src/mapmos/pybind/VoxelHashMap.{hpp,cpp}``),
itself KISS-ICP's map with per-point timestamps and a belief per voxel:

- a point's voxel is ``floor(p / voxel_size)`` per axis, in double precision;
- :class:`LocalMap`: a voxel keeps its first ``max_points_per_voxel`` points (later ones are
  dropped), each with the scan it came from; after every update, voxels whose corner
  ``voxel * voxel_size`` lies ``max_distance`` or more from the sensor are erased;
- :class:`BeliefMap`: one value per voxel, starting at 0; an update adds, to every voxel it
  touches, the mean of the logits of that update's points inside the voxel (MapMOS'
  ``Belief::accumulatePartialUpdate`` then ``update``); unknown voxels read 0; far voxels are
  erased by the same corner rule.

Voxels are stored as int64 keys (21 bits per axis) in sorted arrays, so lookups are
``searchsorted`` and updates vectorised. Inside a voxel, points keep their insertion order.
"""

from __future__ import annotations

import numpy as np

_BITS = 21
_OFFSET = 1 << (_BITS - 1)
_MASK = (1 << _BITS) - 1


def point_voxels(points: np.ndarray, voxel_size: float) -> np.ndarray:
    """``floor(p / voxel_size)`` per axis in float64, as int64 (M, 3)."""
    return np.floor(np.asarray(points, dtype=np.float64) / float(voxel_size)).astype(np.int64)


def voxel_keys(voxels: np.ndarray) -> np.ndarray:
    """One sortable int64 key per voxel row; raises when a voxel lies outside the +-2**20 box."""
    v = np.asarray(voxels, dtype=np.int64) + _OFFSET
    if v.size and (v.min() < 0 or v.max() > _MASK):
        raise ValueError(f"a point lies more than {_OFFSET} voxels from the origin of the sequence's first pose")
    return (v[:, 0] << (2 * _BITS)) | (v[:, 1] << _BITS) | v[:, 2]


def key_voxels(keys: np.ndarray) -> np.ndarray:
    """The voxels (V, 3) int64 of keys made by :func:`voxel_keys`."""
    keys = np.asarray(keys, dtype=np.int64)
    return np.stack([(keys >> (2 * _BITS)) & _MASK, (keys >> _BITS) & _MASK, keys & _MASK], axis=1) - _OFFSET


def _near(keys: np.ndarray, voxel_size: float, origin: np.ndarray, max_distance: float) -> np.ndarray:
    """True for the unique sorted ``keys`` whose voxel corner is closer than ``max_distance`` to ``origin``."""
    corner = key_voxels(keys) * float(voxel_size)
    d2 = np.square(corner - np.asarray(origin, dtype=np.float64)[:3]).sum(axis=1)
    return d2 < float(max_distance) * float(max_distance)


class LocalMap:
    """Past points in voxels of ``voxel_size`` (MapMOS' local map: 0.5 m, 20 points, 100 m).

    Args:
        voxel_size: metres per voxel.
        max_distance: voxels whose corner is this far from the sensor or farther are erased.
        max_points_per_voxel: a voxel keeps its first so many points.
    """

    def __init__(self, voxel_size: float = 0.5, max_distance: float = 100.0, max_points_per_voxel: int = 20) -> None:
        if voxel_size <= 0 or max_distance <= 0 or max_points_per_voxel < 1:
            raise ValueError(f"bad local map: voxel_size={voxel_size}, max_distance={max_distance}, "
                             f"max_points_per_voxel={max_points_per_voxel}")
        self.voxel_size = float(voxel_size)
        self.max_distance = float(max_distance)
        self.max_points_per_voxel = int(max_points_per_voxel)
        self.clear()

    def clear(self) -> None:
        self.keys = np.zeros(0, np.int64)  # sorted; a voxel's points are contiguous, in insertion order
        self.points = np.zeros((0, 3), np.float64)
        self.timestamps = np.zeros(0, np.int64)

    def __len__(self) -> int:
        return len(self.keys)

    @property
    def n_voxels(self) -> int:
        return int(np.count_nonzero(np.diff(self.keys))) + 1 if len(self.keys) else 0

    def update(self, points: np.ndarray, origin: np.ndarray, timestamp: int) -> None:
        """Add ``points`` (world frame) seen at ``timestamp``, then erase the voxels far from ``origin``."""
        self.add(points, timestamp)
        self.remove_far(origin)

    def add(self, points: np.ndarray, timestamp: int) -> None:
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if not len(points):
            return
        new = voxel_keys(point_voxels(points, self.voxel_size))
        held = np.searchsorted(self.keys, new, "right") - np.searchsorted(self.keys, new, "left")
        order = np.argsort(new, kind="stable")  # rank of each new point among the new ones of its voxel
        ranked = new[order]
        rank = np.empty(len(new), np.int64)
        rank[order] = np.arange(len(new)) - np.searchsorted(ranked, ranked, "left")
        taken = order[(held + rank < self.max_points_per_voxel)[order]]  # by voxel, then in arrival order
        at = np.searchsorted(self.keys, new[taken], "right")  # after the voxel's points already held
        self.keys = np.insert(self.keys, at, new[taken])
        self.points = np.insert(self.points, at, points[taken], axis=0)
        self.timestamps = np.insert(self.timestamps, at, np.full(len(at), int(timestamp), np.int64))

    def remove_far(self, origin: np.ndarray) -> None:
        if not len(self.keys):
            return
        starts = np.flatnonzero(np.r_[True, self.keys[1:] != self.keys[:-1]])
        counts = np.diff(np.r_[starts, len(self.keys)])
        keep = np.repeat(_near(self.keys[starts], self.voxel_size, origin, self.max_distance), counts)
        if not keep.all():
            self.keys, self.points, self.timestamps = self.keys[keep], self.points[keep], self.timestamps[keep]


class BeliefMap:
    """A value per voxel of ``voxel_size``: the sum over updates of the mean logit of each update's points.

    Args:
        voxel_size: metres per voxel (MapMOS' belief: 0.25 m).
        max_distance: voxels whose corner is this far from the sensor or farther are erased (150 m).
    """

    def __init__(self, voxel_size: float = 0.25, max_distance: float = 150.0) -> None:
        if voxel_size <= 0 or max_distance <= 0:
            raise ValueError(f"bad belief map: voxel_size={voxel_size}, max_distance={max_distance}")
        self.voxel_size = float(voxel_size)
        self.max_distance = float(max_distance)
        self.clear()

    def clear(self) -> None:
        self.keys = np.zeros(0, np.int64)  # sorted, unique
        self.values = np.zeros(0, np.float64)

    def __len__(self) -> int:
        return len(self.keys)

    def update(self, points: np.ndarray, logits: np.ndarray) -> None:
        """Add to each voxel the mean of the ``logits`` of the ``points`` inside it."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        logits = np.asarray(logits, dtype=np.float64).reshape(-1)
        if len(points) != len(logits):
            raise ValueError(f"{len(points)} points but {len(logits)} logits")
        if not len(points):
            return
        touched, inverse = np.unique(voxel_keys(point_voxels(points, self.voxel_size)), return_inverse=True)
        mean = np.bincount(inverse, weights=logits) / np.bincount(inverse)  # sums in point order, as MapMOS
        at = np.searchsorted(self.keys, touched)
        known = at < len(self.keys)
        known[known] = self.keys[at[known]] == touched[known]
        self.values[at[known]] += mean[known]
        self.keys = np.insert(self.keys, at[~known], touched[~known])
        self.values = np.insert(self.values, at[~known], mean[~known])

    def get(self, points: np.ndarray) -> np.ndarray:
        """The belief of each point's voxel (0 for voxels never updated or erased)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.zeros(len(points), np.float64)
        if not len(points) or not len(self.keys):
            return out
        query = voxel_keys(point_voxels(points, self.voxel_size))
        at = np.minimum(np.searchsorted(self.keys, query), len(self.keys) - 1)
        hit = self.keys[at] == query
        out[hit] = self.values[at[hit]]
        return out

    def remove_far(self, origin: np.ndarray) -> None:
        if len(self.keys):
            keep = _near(self.keys, self.voxel_size, origin, self.max_distance)
            self.keys, self.values = self.keys[keep], self.values[keep]

    def voxels(self) -> tuple[np.ndarray, np.ndarray]:
        """(V, 3) voxels and their beliefs."""
        return key_voxels(self.keys), self.values.copy()


def kiss_preprocess(points: np.ndarray, min_range: float, max_range: float, voxel_size: float) -> np.ndarray:
    """What KISS-ICP adds to its map from one scan (sensor frame, no deskewing): the points with
    ``min_range < range < max_range``, then the first point of each voxel of ``voxel_size / 2``
    (KISS-ICP's ``Preprocessor`` and ``voxelize``'s ``frame_downsample``). The points keep their order
    of first occurrence (KISS-ICP returns them in its hash map's order)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    r = np.sqrt(np.einsum("ij,ij->i", points, points))
    kept = points[(r < max_range) & (r > min_range)]
    if not len(kept):
        return kept
    _, first = np.unique(voxel_keys(point_voxels(kept, 0.5 * voxel_size)), return_index=True)
    return kept[np.sort(first)]
