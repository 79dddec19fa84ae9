"""Dataset readers behind one entry point, :func:`open_sequence`.

Adding a dataset: one module here with a :class:`~mos4d_bench.datasets.base.Sequence`
subclass, and one line in :data:`DATASETS`. Outside packages register
``NAME = "module:Class"`` in the entry-point group ``mos4d_bench.datasets``.
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

from mos4d_bench.datasets.base import LabelPolicy, Sequence
from mos4d_bench.datasets.kitti_io import DatasetError
from mos4d_bench.registry import lookup, with_entry_points

ENTRY_POINT_GROUP = "mos4d_bench.datasets"

# name -> "module:Class"; imported only when used.
DATASETS: dict[str, str] = {
    "semantickitti": "mos4d_bench.datasets.semantickitti:SemanticKittiSequence",
    "apollo": "mos4d_bench.datasets.apollo:ApolloSequence",
    "generic": "mos4d_bench.datasets.generic:GenericSequence",
    "synthetic": "mos4d_bench.datasets.synthetic:SyntheticSequence",
    "rosbag": "mos4d_bench.datasets.rosbag:RosbagSequence",
    "helimos": "mos4d_bench.datasets.helimos:HelimosSequence",
    "nuscenes": "mos4d_bench.datasets.nuscenes:NuscenesSequence",
}


def available_datasets() -> dict[str, str]:
    """The project's formats plus those outside packages register as entry points."""
    return with_entry_points(DATASETS, ENTRY_POINT_GROUP)


def dataset_class(format: str) -> type[Sequence]:
    return lookup(available_datasets(), format, "dataset format")


def open_sequence(root: str | Path, sequence: str | int, format: str = "semantickitti", frames: Any = None,
                  poses: str | Path = "file", kiss_icp: dict[str, Any] | None = None, **kwargs: Any) -> Sequence:
    """Open one sequence of a dataset.

    Args:
        root: the dataset root (for SemanticKITTI, the folder holding ``sequences/``).
        sequence: the sequence id, e.g. ``"08"`` or ``8``.
        format: a name in :data:`DATASETS`.
        frames: a ``slice`` or a ``(start, stop)`` pair of frame numbers (stop exclusive).
        poses: the pose source: ``"file"`` (the format's own), ``"kiss-icp"`` (estimated, cached),
            ``"identity"`` (none), a KITTI-style poses file, or a name the reader offers
            (:mod:`mos4d_bench.datasets.poses`).
        kiss_icp: KISS-ICP configuration overrides for ``poses="kiss-icp"``.
        **kwargs: reader-specific options.

    Returns:
        A lazy :class:`Sequence`: ``len(seq)`` scans, ``seq[i]`` a :class:`~mos4d_bench.types.Scan`.
    """
    from mos4d_bench.datasets.poses import apply_pose_source

    cls = dataset_class(format)
    if poses not in (None, "file") and "poses_required" in inspect.signature(cls).parameters:
        kwargs.setdefault("poses_required", False)  # the format's own poses are only a reference then
    seq = cls(root, sequence, frames=frames, **kwargs)
    return apply_pose_source(seq, poses, kiss_icp=kiss_icp)


__all__ = ["DATASETS", "DatasetError", "LabelPolicy", "Sequence", "available_datasets", "dataset_class",
           "open_sequence"]
