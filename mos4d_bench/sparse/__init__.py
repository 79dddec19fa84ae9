"""A sparse N-D convolution engine in torch with MinkowskiEngine semantics.

Runs the same pure-torch code on CPU and CUDA and is differentiable throughout; on a CPU its
convolutions take a fused compiled path when a C++ compiler is there. Main entry points:

- :class:`SparseTensor` ``(coordinates, features, tensor_stride=1)``: integer
  coordinates ``[batch, x, y, z, t]`` and features; tensors derived from one input share
  a :class:`CoordinateManager` that caches coordinate sets and kernel maps.
- :func:`quantize` ``(coordinates, features, quantization)`` -> ``(tensor,
  inverse_map)``: voxelize points (features averaged per voxel);
  ``tensor.slice(inverse_map)`` maps voxel rows back to points.
- :class:`Conv` ``(in_channels, out_channels, kernel_size, stride=1, dimension=4,
  transpose=False, bias=False)``: kernel ``[K, C_in, C_out]`` (``[C_in, C_out]`` when
  ``K == 1``), ``out[o] = sum_k in[o + off_k * tensor_stride] @ W[k]``.
- :func:`kernel_offsets` ``(kernel_size, dimension=4)`` -> ``(K, D)`` offsets in weight
  order (x fastest, time slowest; odd sizes centred, even sizes from 0).
- :class:`BatchNorm`, :class:`ReLU`, :func:`cat`: feature-wise layers.
- :func:`sparse_conv` ``(features, weight, kernel_map)``: the differentiable core;
  :meth:`CoordinateManager.conv_map` / :meth:`~CoordinateManager.conv_transpose_map`
  give the (cached) :class:`KernelMap` of a layer.

Modules: ``coords`` (first-occurrence unique rows, the trie :class:`CoordinateIndex`),
``kernel_map`` (offsets, kernel tables, gather plans and per-offset pairs, cached for the
backward), ``tensor`` (SparseTensor, the coordinate manager), ``quantize``, ``functional``
(the differentiable conv op and the per-layer choice of its path: on a CPU ``fused_conv``,
one compiled pass per layer, built on first use with the machine's C++ compiler and cached
(``MOS4D_SPARSE_FUSED=0`` switches it off); otherwise, and as its reference, two exact
pure-torch paths: ``proj_conv``, dense projection + fused gather-reduce for large thin
layers, and ``pair_conv``, gather-GEMM-scatter per offset for coarse wide ones;
``GROUP_ELEMENTS`` bounds the scratch memory), ``conv``, ``nn``, ``workspace`` (reused
scratch buffers; one engine call at a time per process).
"""

from .conv import Conv, ConvTranspose
from .coords import CoordinateIndex, unique_rows
from .functional import sparse_conv
from .kernel_map import KernelMap, kernel_offsets
from .nn import BatchNorm, ReLU
from .quantize import quantize, voxel_coordinates
from .tensor import CoordinateManager, SparseTensor, cat

__all__ = [
    "BatchNorm",
    "Conv",
    "ConvTranspose",
    "CoordinateIndex",
    "CoordinateManager",
    "KernelMap",
    "ReLU",
    "SparseTensor",
    "cat",
    "kernel_offsets",
    "quantize",
    "sparse_conv",
    "unique_rows",
    "voxel_coordinates",
]
