"""Sparse convolution as a differentiable op over a :class:`KernelMap`.

``out[o] = sum_k in[i] @ W[k]`` over the map's pairs ``(i, o)`` of offset ``k``.

On a CPU every layer takes the fused path (:mod:`.fused_conv`, compiled on first use): one
pass that gathers, multiplies and accumulates per output row, forward and backward
(:func:`use_fused`). Without a compiler, with ``MOS4D_SPARSE_FUSED=0``, for other dtypes
and on CUDA, two exact pure-torch ways compute it, chosen per layer by a cost estimate
(:func:`use_pairs`); they are also the reference the fused path is tested against:

- the projection path (:mod:`.proj_conv`): dense GEMMs over every (input, offset) slot and
  one fused gather-reduce; it suits large, thin layers (the fine levels of the U-Net),
- the pair path (:mod:`.pair_conv`): gather, GEMM and scatter per offset over the pairs
  that exist only; it suits coarse, wide layers, whose arrays stay in cache.

Both run on CPU and CUDA; on a GPU the projection path is always taken (a few large
kernels instead of a Python loop of small ones per offset). The backward reuses the
forward's kernel map and everything cached on it (plans, pairs, the transposed table)
and the one-channel layer's im2col; it builds no map, plan or transposed table (see
:mod:`.pair_conv` for the one gather it repeats, and why).
"""

from __future__ import annotations

import torch

from . import fused_conv, pair_conv, proj_conv
from .kernel_map import KernelMap

# Elements of the projection buffer ``Y`` per offset group (128 MB of float32): fewer,
# larger groups are faster, smaller ones bound the workspace. Tunable.
GROUP_ELEMENTS = 1 << 25

# Cost model of the two paths on a CPU (nanoseconds, fitted on one core of the 2-core
# machine on MinkUNet14's layers): the projection path writes every (input, offset,
# channel) slot, at ~1 ns each or the GEMM's compute (~0.026 ns per input channel) if
# larger; the pair path costs ~25 ns per pair plus per-channel and GEMM terms. Inputs
# beyond PAIR_MAX_ROWS leave the cache and always take the projection path.
PAIR_MAX_ROWS = 100_000
_PAIR_NS = 25.0
_PAIR_CHANNEL_NS = 0.5
_PAIR_FLOP_NS = 0.04
_SLOT_NS = 1.0
_SLOT_CHANNEL_NS = 0.026


def use_fused(device: torch.device, dtype: torch.dtype) -> bool:
    """True when the fused compiled path runs this layer (CPU, float32/float64, library built)."""
    return fused_conv.supports(device, dtype)


def use_pairs(kmap: KernelMap, c_in: int, c_out: int, device: torch.device) -> bool:
    """True when the pair path is expected to be faster than the projection path for this layer."""
    if device.type != "cpu" or c_in == 1 or kmap.n_in > PAIR_MAX_ROWS or kmap.volume == 1:
        return False
    projection = kmap.n_in * kmap.volume * c_out * max(_SLOT_NS, _SLOT_CHANNEL_NS * c_in)
    pairs = sum(kmap.counts) * (_PAIR_NS + _PAIR_CHANNEL_NS * (c_in + c_out) + _PAIR_FLOP_NS * c_in * c_out)
    return pairs < projection


def gather_conv(features: torch.Tensor, weight: torch.Tensor, kmap: KernelMap) -> torch.Tensor:
    """Non-differentiable core: ``out[o] = sum over pairs of features[i] @ weight[k]``.

    Args:
        features: ``(kmap.n_in, C_in)``.
        weight: ``(K, C_in, C_out)``.
        kmap: the kernel map.

    Returns:
        ``(kmap.n_out, C_out)`` (a new tensor).
    """
    return _forward(features, weight, kmap, keep=False)[0]


def _forward(features, weight, kmap, keep):
    """``(out, path, saved)``: ``saved`` is what the backward reuses (im2col or gathered inputs) when ``keep``."""
    n_in, c_in = features.shape
    c_out = weight.shape[2]
    if n_in == 0 or kmap.n_out == 0:
        return features.new_zeros((kmap.n_out, c_out)), "empty", None
    features = features.contiguous()
    if use_fused(features.device, features.dtype):
        return fused_conv.forward(features, weight, kmap), "fused", None
    if c_in == 1:
        cols = proj_conv.im2col_single(features, kmap, scratch=not keep)
        return torch.mm(cols, weight[:, 0, :]), "single", (cols if keep else None)
    if use_pairs(kmap, c_in, c_out, features.device):
        return pair_conv.forward(features, weight, kmap), "pairs", None
    return proj_conv.forward(features, weight, kmap, GROUP_ELEMENTS), "projection", None


class _SparseConv(torch.autograd.Function):
    @staticmethod
    def forward(ctx, features, weight, kmap, keep):
        out, path, saved = _forward(features, weight, kmap, keep)
        ctx.kmap, ctx.path = kmap, path
        ctx.save_for_backward(features, weight, saved)
        return out

    @staticmethod
    def backward(ctx, grad_out):
        features, weight, saved = ctx.saved_tensors
        kmap, path = ctx.kmap, ctx.path
        need_in, need_w = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        if path == "empty":
            return (torch.zeros_like(features) if need_in else None,
                    torch.zeros_like(weight) if need_w else None, None, None)
        grad_out = grad_out.contiguous()
        if path == "fused":
            grad_in, grad_w = fused_conv.backward(features, weight, grad_out, kmap, need_in, need_w)
        elif path == "pairs":
            grad_in, grad_w = pair_conv.backward(features, weight, grad_out, kmap, need_in, need_w)
        elif path == "single":  # the forward's im2col gives the weight gradient
            grad_w = torch.mm(saved.t(), grad_out).unsqueeze(1) if need_w else None
            grad_in = None
            if need_in:
                grad_in, _ = proj_conv.backward(features, weight, grad_out, kmap, GROUP_ELEMENTS, True, False)
        else:
            grad_in, grad_w = proj_conv.backward(features, weight, grad_out, kmap, GROUP_ELEMENTS, need_in, need_w)
        return grad_in, grad_w, None, None


def sparse_conv(features: torch.Tensor, weight: torch.Tensor, kmap: KernelMap) -> torch.Tensor:
    """Differentiable sparse convolution over a kernel map.

    Args:
        features: ``(kmap.n_in, C_in)`` input features.
        weight: ``(K, C_in, C_out)`` kernel, ``K == kmap.volume``.
        kmap: pairs per offset.

    Returns:
        ``(kmap.n_out, C_out)`` output features.
    """
    if weight.dim() != 3 or weight.shape[0] != kmap.volume:
        raise ValueError(f"weight {tuple(weight.shape)} does not fit a kernel of volume "
                         f"{kmap.volume}")
    if features.shape[1] != weight.shape[1]:
        raise ValueError(f"features have {features.shape[1]} channels, weight expects "
                         f"{weight.shape[1]}")
    # what the weight gradient reuses is kept only when there will be one (not under no_grad)
    keep = torch.is_grad_enabled() and weight.requires_grad
    return _SparseConv.apply(features, weight, kmap, keep)
