"""MapMOS' network input and forward pass on mos4d_bench.sparse (``src/mapmos/mapmos_net.py``).

MapMOS runs 4DMOS' MinkUNet14 (``CustomMinkUNet14``, the same layers and key names) with one
input and one output channel on one 4D cloud: the current scan at ``t = 0`` and the local
map's points at ``t = -1``, coordinates ``[batch, x / voxel, y / voxel, z / voxel, t]``
floored in float32 (MinkowskiEngine's ``TensorField``). Each point's feature comes from the
scan it was taken in: ``1 + (i_max - i) / (i_max - i_min)`` over the points fed (1 for the
current scan, 2 for the oldest map points; 1 everywhere when all share one index), and a
voxel's feature is the mean of its points' (``TensorField.sparse()``, unweighted average).
The one output per voxel is sliced back to the points: a moving logit.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from mos4d_bench.methods.mos4d.network import INIT_DIM, PLANES, MinkUNet14
from mos4d_bench.methods.mos4d.network import voxelize as mos4d_voxelize
from mos4d_bench.sparse import SparseTensor
from mos4d_bench.sparse.tensor import average_rows

SCAN_T, MAP_T = 0.0, -1.0


def build_network(planes: Sequence[int] = PLANES, init_dim: int = INIT_DIM) -> MinkUNet14:
    """MapMOS' ``CustomMinkUNet14(in_channels=1, out_channels=1, D=4)``."""
    return MinkUNet14(in_channels=1, out_channels=1, planes=tuple(planes), init_dim=int(init_dim))


def index_features(indices: torch.Tensor) -> torch.Tensor:
    """MapMOS' per-point feature from the scan index of each point, in float32 (``MapMOSNet.forward``)."""
    indices = torch.as_tensor(indices, dtype=torch.float32).reshape(-1)
    if not len(indices):
        return indices.reshape(-1, 1)
    i_max, i_min = torch.max(indices), torch.min(indices)
    if i_min == i_max:
        return torch.ones_like(indices).reshape(-1, 1)
    return (1 + (i_max - indices) / (i_max - i_min)).reshape(-1, 1)


def voxelize(points: torch.Tensor, features: torch.Tensor, voxel_size: float,
             device: torch.device | str | None = None) -> tuple[SparseTensor, torch.Tensor]:
    """Voxels of ``[batch, x / voxel_size, y / voxel_size, z / voxel_size, t]`` with the mean feature of their points.

    Args:
        points: ``(M, 4)`` ``[x, y, z, t]`` (batch 0) or ``(M, 5)`` ``[batch, x, y, z, t]``.
        features: ``(M, C)`` or ``(M,)`` point features.
        voxel_size: metres per voxel.
        device: where the tensor lives (default: the points').

    Returns:
        ``(tensor, inverse)``: the stride-1 voxel tensor (voxels in sorted order; per-point outputs do
        not depend on it) and ``(M,)`` int64, the voxel row of every point.
    """
    # 4DMOS' voxels (the same float32 flooring, sorted order and inverse), with MapMOS's mean features
    # in place of 4DMOS's constant one.
    tensor, inverse = mos4d_voxelize(points, voxel_size, channels=1, device=device)
    features = torch.as_tensor(features).to(device=tensor.device, dtype=torch.float32).reshape(len(inverse), -1)
    return tensor.replace_feature(average_rows(features, inverse, len(tensor))), inverse


def forward_points(network: MinkUNet14, points: torch.Tensor, features: torch.Tensor,
                   voxel_size: float) -> torch.Tensor:
    """Per-point logits ``(M, out_channels)`` of ``network`` for points with their features."""
    device = next(network.parameters()).device
    tensor, inverse = voxelize(points, features, voxel_size, device)
    return network(tensor).slice(inverse)


def stack_input(scan: torch.Tensor, map_points: torch.Tensor, scan_index: float, map_indices: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
    """MapMOS' ``predict`` input: ``(S + K, 4)`` ``[x, y, z, t]`` (scan at t = 0, map at t = -1), scan first,
    and the ``(S + K, 1)`` features of their scan indices."""
    scan = torch.as_tensor(scan, dtype=torch.float32).reshape(-1, 3)
    map_points = torch.as_tensor(map_points, dtype=torch.float32).reshape(-1, 3)
    t = torch.cat([torch.full((len(scan), 1), SCAN_T), torch.full((len(map_points), 1), MAP_T)])
    xyzt = torch.cat([torch.cat([scan, map_points]), t], dim=1)
    indices = torch.cat([torch.full((len(scan),), float(scan_index)),
                         torch.as_tensor(map_indices, dtype=torch.float32).reshape(-1)])
    return xyzt, index_features(indices)


@torch.inference_mode()
def predict(network: MinkUNet14, scan: torch.Tensor, map_points: torch.Tensor, scan_index: float,
            map_indices: torch.Tensor, voxel_size: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The moving logits of the scan's points and of the map's points (float32, on the CPU)."""
    xyzt, features = stack_input(scan, map_points, scan_index, map_indices)
    if not len(xyzt):
        return torch.zeros(0), torch.zeros(0)
    logits = forward_points(network, xyzt, features, voxel_size)[:, 0].float().cpu()
    n = len(torch.as_tensor(scan).reshape(-1, 3))
    return logits[:n], logits[n:]
