"""Kernel offsets and kernel maps (input/output row pairs per kernel offset).

Conventions follow MinkowskiEngine: offsets are enumerated with dimension 0 (x)
varying fastest and the last dimension (time) slowest, ``k = ix + kx*(iy + ky*(iz +
kz*it))``; odd sizes are centred (``{-1, 0, 1}``), even sizes start at zero
(``{0, ..., k-1}``). A kernel map lists, for every offset ``k``, the pairs
``(in_row, out_row)`` with ``in_coord == out_coord + offset_k * tensor_stride``
(convolution) or ``out_coord == in_coord + offset_k * tensor_stride`` (transposed).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from .coords import CoordinateIndex
from .workspace import workspace


def expand(value: int | Sequence[int], dimension: int, name: str = "value") -> tuple[int, ...]:
    """Broadcast an int or a sequence to a ``dimension``-tuple of ints."""
    if isinstance(value, torch.Tensor):
        value = value.tolist()
    if isinstance(value, int):
        return (int(value),) * dimension
    out = tuple(int(v) for v in value)
    if len(out) != dimension:
        raise ValueError(f"{name} {tuple(value)} does not have {dimension} entries")
    return out


def kernel_offsets(kernel_size: int | Sequence[int], dimension: int = 4,
                   device: torch.device | str | None = None) -> torch.Tensor:
    """Kernel offsets in weight order (MinkowskiEngine's).

    Args:
        kernel_size: an int or one size per dimension.
        dimension: number of coordinate axes (4 for x, y, z, t).
        device: device of the result.

    Returns:
        ``(K, dimension)`` int64; row ``k`` is the offset multiplied by ``W[k]``. For
        ``[2, 2, 2, 1]`` the rows are ``[0,0,0,0], [1,0,0,0], [0,1,0,0], [1,1,0,0],
        [0,0,1,0], ...``.
    """
    sizes = expand(kernel_size, dimension, "kernel_size")
    if any(s < 1 for s in sizes):
        raise ValueError(f"kernel sizes must be positive, got {sizes}")
    ranges = [torch.arange(s, device=device) - (s // 2 if s % 2 else 0) for s in sizes]
    # meshgrid over reversed axes with 'ij' makes the last listed axis (x) fastest.
    grids = torch.meshgrid(*ranges[::-1], indexing="ij")
    return torch.stack([g.reshape(-1) for g in grids[::-1]], dim=1)


def axis_offsets(kernel_size: Sequence[int], dilation: Sequence[int]) -> list[list[int]]:
    """Per-axis offset lists (ascending, times dilation), batch axis ``[0]`` first."""
    out = [[0]]
    for size, dil in zip(kernel_size, dilation):
        start = -(size // 2) if size % 2 else 0
        out.append([(start + i) * dil for i in range(size)])
    return out


def offset_ids(remainder: torch.Tensor, sizes: Sequence[int]) -> torch.Tensor:
    """Weight index of non-negative per-axis offsets ``(N, D)`` of an even kernel."""
    ids = torch.zeros(remainder.shape[0], dtype=torch.long, device=remainder.device)
    scale = 1
    for d, s in enumerate(sizes):
        ids += remainder[:, d] * scale
        scale *= s
    return ids


class KernelMap:
    """Which input row each output row reads at every kernel offset.

    ``table[o, k]`` is the input row at offset ``k`` of output row ``o``, or ``n_in`` when
    that input does not exist (int32, row-major so that a row lists one output's
    neighbourhood). Within one offset an input row feeds at most one output row.

    Args:
        table: ``(n_out, K)`` int32.
        n_in: number of input rows (the sentinel).
        symmetric: offset ``K-1-k`` is the negation of offset ``k`` and input and output
            sets coincide, so the transposed map is this one with the offsets reversed.
    """

    def __init__(self, table: torch.Tensor, n_in: int, symmetric: bool = False):
        self.table = table
        self.n_in = int(n_in)
        self.n_out = int(table.shape[0])
        self.symmetric = symmetric
        self._plans: dict[int, list] = {}
        self._transposed: KernelMap | None = None
        self._counts: list[int] | None = None
        self._pairs: list[tuple[torch.Tensor, torch.Tensor]] | None = None
        # the fused CPU path's pair lists of the table (fused_conv.pair_lists), made on first use
        self.fused_lists: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None

    @property
    def volume(self) -> int:
        return int(self.table.shape[1])

    @property
    def counts(self) -> list[int]:
        """Number of pairs per offset."""
        if self._counts is None:
            self._counts = (self.table < self.n_in).sum(0).tolist()
        return self._counts

    def pairs(self, k: int) -> tuple[torch.Tensor, torch.Tensor]:
        """``(in_rows, out_rows)`` (int64) of offset ``k``, output rows ascending."""
        col = self.table[:, k]
        out_rows = torch.nonzero(col < self.n_in).squeeze(1)
        return col[out_rows].long(), out_rows

    def pairs_by_offset(self) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """``(in_rows, out_rows)`` of every offset, computed once from one transposed copy of the table.

        A symmetric map's offset ``K-1-k`` holds the pairs of ``k`` with inputs and outputs
        swapped, so only half of them are searched (the mirrored half's output rows are then
        not ascending). Cached: a layer's forward and backward and every layer on the same
        map share them.
        """
        if self._pairs is None:
            volume = self.volume
            half = (volume + 1) // 2 if self.symmetric else volume
            columns = self.table[:, :half].t().contiguous()  # one pass; rows are then contiguous
            found = torch.nonzero(columns < self.n_in)  # (k, out_row), k-major, out rows ascending
            counts = torch.bincount(found[:, 0], minlength=half).tolist()
            in_rows = columns[found[:, 0], found[:, 1]].long()
            out_rows = found[:, 1]
            pairs = list(zip(in_rows.split(counts), out_rows.split(counts)))
            if self.symmetric:
                pairs += [(o, i) for i, o in reversed(pairs[: volume - half])]
            self._pairs = pairs
            self._counts = [len(i) for i, _ in pairs]
        return self._pairs

    def transposed(self) -> KernelMap:
        """The same pairs with inputs and outputs swapped (cached both ways)."""
        if self._transposed is None:
            if self.symmetric:
                table = self.table.flip(1)
            else:
                table = torch.full((self.n_in, self.volume), self.n_out, dtype=torch.int32,
                                   device=self.table.device)
                for k in range(self.volume):
                    in_rows, out_rows = self.pairs(k)
                    table[in_rows, k] = out_rows.int()
            t = KernelMap(table, self.n_out, self.symmetric)
            t._transposed = self
            self._transposed = t
        return self._transposed

    def planned_groups(self) -> list[int]:
        """Group sizes with a cached plan, largest first."""
        return sorted(self._plans, reverse=True)

    def plan(self, group: int) -> list[tuple[int, int, torch.Tensor, torch.Tensor]]:
        """Gather plan for offsets taken ``group`` at a time (cached per group size).

        For each group ``[k0, k1)`` returns ``(k0, k1, index, bag_start)``: ``index``
        lists ``in_row * (k1 - k0) + (k - k0)`` of the group's pairs sorted by output row
        and ``bag_start`` ``(n_out,)`` where each output row's entries begin, the layout
        of ``torch.nn.functional.embedding_bag`` (int32, or int64 for huge inputs).
        """
        group = max(1, min(group, self.volume))
        cached = self._plans.get(group)
        if cached is not None:
            return cached
        wide = self.n_in * group >= 2**31 - 1
        dtype = torch.int64 if wide else torch.int32
        plan = []
        for k0 in range(0, self.volume, group):
            k1 = min(self.volume, k0 + group)
            width = k1 - k0
            rows = self.table[:, k0:k1]  # row-major order is output-major
            n = rows.numel()
            local = torch.arange(width, dtype=dtype, device=rows.device)
            flat = workspace.get(n, dtype, rows.device, "plan_flat").view(rows.shape)
            torch.mul(rows, width, out=flat).add_(local)
            # absent inputs (row n_in) are exactly the entries >= n_in * width: one contiguous compare
            valid = torch.ge(flat, self.n_in * width, out=workspace.get(
                n, torch.bool, rows.device, "plan_valid").view(rows.shape)).logical_not_()
            if flat.device.type == "cpu":  # numpy's compress is several times faster than masked_select
                index = torch.from_numpy(np.compress(valid.numpy().reshape(-1), flat.numpy().reshape(-1)))
            else:
                index = torch.masked_select(flat, valid)
            count = valid.sum(1, dtype=dtype)
            start = torch.cumsum(count, 0, dtype=dtype).sub_(count)
            plan.append((k0, k1, index, start))
        self._plans[group] = plan
        return plan


def _scatter_table(n_out: int, volume: int, n_in: int, targets: torch.Tensor,
                   offsets: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """``(n_out, volume)`` table with ``table[targets, offsets] = values``.

    Targets equal to ``n_out`` (no output) land in a spare slot past the end.
    """
    flat = torch.full((n_out * volume + 1,), n_in, dtype=torch.int32, device=values.device)
    lin = torch.where(targets < n_out, targets.long() * volume + offsets, n_out * volume)
    flat[lin] = values.int()
    return flat[:n_out * volume].view(n_out, volume)


def submanifold_map(index: CoordinateIndex, coords: torch.Tensor,
                    axes: list[list[int]]) -> KernelMap:
    """Kernel map of a convolution whose output coordinates equal its input's.

    Args:
        index: index of ``coords``.
        coords: ``(N, 1+D)`` rows in units of the tensor stride.
        axes: per-axis offsets in the same units (see :func:`axis_offsets`).
    """
    symmetric = all(v == [-x for x in reversed(v)] for v in axes)
    return KernelMap(index.neighbour_table(coords, axes), coords.shape[0], symmetric)


def query_map(index: CoordinateIndex, base: torch.Tensor, axes: list[list[int]],
              base_is_output: bool, n_in: int, n_out: int) -> KernelMap:
    """Kernel map from looking up ``base + offset`` in an indexed set.

    Args:
        index: index of the looked-up set.
        base: ``(B, 1+D)`` rows in the index's units.
        axes: per-axis offsets in the index's units.
        base_is_output: True for a convolution (base = outputs, index = inputs), False
            for a transposed one (base = inputs, index = outputs).
        n_in: number of input rows.
        n_out: number of output rows.
    """
    found = index.neighbour_table(base, axes)
    if base_is_output:
        return KernelMap(found, n_in)
    volume = found.shape[1]
    offs = torch.arange(volume, device=base.device).repeat(base.shape[0])
    rows = torch.arange(base.shape[0], device=base.device).repeat_interleave(volume)
    return KernelMap(_scatter_table(n_out, volume, n_in, found.view(-1), offs, rows), n_in)


def parent_map(child_of: torch.Tensor, remainder: torch.Tensor, sizes: Sequence[int],
               n_fine: int, n_coarse: int, fine_is_input: bool) -> KernelMap:
    """Kernel map when kernel size equals stride: every fine row has one coarse parent.

    Args:
        child_of: ``(n_fine,)`` coarse row of every fine row (``n_coarse`` = none).
        remainder: ``(n_fine, D)`` fine coordinate minus parent, in fine units.
        sizes: kernel size per axis.
        n_fine: number of fine rows.
        n_coarse: number of coarse rows.
        fine_is_input: True for a strided convolution, False for a transposed one.
    """
    volume = 1
    for s in sizes:
        volume *= s
    kid = offset_ids(remainder, sizes)
    child_of = child_of.long()
    fine = torch.arange(n_fine, device=kid.device)
    if fine_is_input:
        return KernelMap(_scatter_table(n_coarse, volume, n_fine, child_of, kid, fine), n_fine)
    return KernelMap(_scatter_table(n_fine, volume, n_coarse, fine, kid, child_of), n_coarse)
