"""The fused path of a sparse convolution on a CPU: one compiled pass per layer.

For every output row the kernel (``fused_conv.cpp`` beside this file) reads the row's
neighbourhood from the map's table, multiplies each present input row by ``W[k]`` and
accumulates into a private buffer, offsets in ascending order, then writes the row once:
no projection buffer over absent slots (the projection path's cost), no per-offset
gather and scatter through memory (the pair path's), no atomics. Rows are taken 64 at a
time, offset by offset, so that ``W[k]`` stays in cache for the block; the inner
row-times-matrix is compiled per output width (8-96 channels) so that its accumulators
live in vector registers. A block's present pairs are listed per offset in one pass over
its table rows; thin layers (up to 8 input channels into one vector of 8 outputs) instead
compute every slot, an absent input read as zeros, which costs less than listing them.
Backward (``fused_grad.cpp`` for the weight gradient): the input gradient is the same kernel
over the transposed table with ``W[k]^T`` (a symmetric map's own table read with the offsets
reversed, so nothing is built); the weight gradient sums ``x_i^T g_o`` per offset over
listed panels of pairs, a partial sum per chunk of output rows and the chunks added in a
fixed order. No result depends on the thread count. Summation per output row is offset by
offset, ascending, as in the projection path's gather, so results differ from the
pure-torch paths only by the order within each product (last bits of float32).

Why ctypes and not ``torch.utils.cpp_extension``: the kernel needs raw pointers only, so it
is plain C++ with a C ABI and OpenMP; without torch's headers it compiles in seconds
instead of the better part of a minute on these 2-core machines, needs neither Python's
headers nor ninja, and the cached library does not depend on torch's C++ ABI. It links
``libgomp.so.1``, which resolves to the copy torch has already loaded, so the kernel
shares torch's OpenMP thread pool; it runs ``torch.get_num_threads()`` threads.

Built on first use with the machine's C++ compiler (``$CXX``, else ``c++``/``g++``/
``clang++``) and cached under ``$MOS4D_BENCH_CACHE/sparse-fused`` (default
``~/.cache/mos4d-bench``), keyed by the source, the compiler, the flags and the CPU's
feature flags (``-march=native`` code only runs where it was built). Without a compiler,
or when the build fails, one warning says so and the pure-torch paths are used.
``MOS4D_SPARSE_FUSED=0`` switches this path off.

Results are fingerprinted on the Python sources they import (:mod:`mos4d_bench.fingerprint`),
which do not include the C++ files: ``SOURCE_SHA256`` pins them, so that a change to a kernel
is a change to this module too. Sources that do not match are not built (the pure-torch paths
run, after the warning); a test checks the pin.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import torch

from .kernel_map import KernelMap

SOURCES = tuple(Path(__file__).with_name(name) for name in ("fused_conv.h", "fused_conv.cpp", "fused_grad.cpp"))
# sources_sha256() of the files above (see the module doc)
SOURCE_SHA256 = "ab386ef2c2baa509ef9bf738fb2d750486799115cf0a82084e6596b62560620e"
FLAGS = ("-O3", "-march=native", "-fopenmp", "-fPIC", "-shared", "-std=c++17")
ENV = "MOS4D_SPARSE_FUSED"
ABI = 1  # mos4d_fused_abi() of a library this module can call

_ARGS = {
    "gather_mm": [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int, ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p,
                  ctypes.c_int64, ctypes.c_int, ctypes.c_int, ctypes.c_void_p, ctypes.c_int],
    "weight_grad": [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int, ctypes.c_void_p, ctypes.c_int, ctypes.c_void_p,
                    ctypes.c_int64, ctypes.c_int, ctypes.c_void_p, ctypes.c_int],
}
_SUFFIX = {torch.float32: "f32", torch.float64: "f64"}
_state: dict = {}  # "lib": the loaded library, or None once it could not be had


def enabled() -> bool:
    """False when ``MOS4D_SPARSE_FUSED=0`` switches the fused path off."""
    return os.environ.get(ENV, "1").strip() != "0"


def available() -> bool:
    """The fused path is switched on and its library loads (built on the first call)."""
    return enabled() and library() is not None


def supports(device: torch.device, dtype: torch.dtype) -> bool:
    """This path can run a layer of features on ``device`` of ``dtype``."""
    return device.type == "cpu" and dtype in _SUFFIX and available()


def library() -> ctypes.CDLL | None:
    """The compiled kernels, built and cached on first use; None (after one warning) if they cannot be."""
    if "lib" not in _state:
        try:
            _state["lib"] = _load(_build())
        except Exception as exc:  # noqa: BLE001 - any failure means: use the pure-torch paths
            _state["lib"] = None
            reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else type(exc).__name__
            warnings.warn(f"mos4d_bench.sparse: no fused CPU convolution ({reason[:200]}); "
                          "using the pure-torch paths", RuntimeWarning, stacklevel=2)
    return _state["lib"]


def sources_sha256() -> str:
    """sha256 over the C++ sources' names and bytes."""
    digest = hashlib.sha256()
    for path in SOURCES:
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def cache_dir() -> Path:
    return Path(os.environ.get("MOS4D_BENCH_CACHE") or Path.home() / ".cache" / "mos4d-bench") / "sparse-fused"


def _compiler() -> str:
    for name in (os.environ.get("CXX"), "c++", "g++", "clang++"):
        if name and shutil.which(name):
            return shutil.which(name)
    raise RuntimeError("no C++ compiler found (set CXX)")


def _cpu_id() -> str:
    """The CPU's model and feature flags (what ``-march=native`` compiles for)."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        return "\n".join(sorted({ln for ln in lines if ln.startswith(("flags", "model name", "Features"))}))
    except OSError:
        return f"{platform.machine()} {platform.processor()}"


def _build() -> Path:
    cxx = _compiler()
    version = subprocess.run([cxx, "--version"], capture_output=True, text=True, timeout=60).stdout
    source = sources_sha256()
    if source != SOURCE_SHA256:
        raise RuntimeError("the C++ sources do not match fused_conv.SOURCE_SHA256")
    key = hashlib.sha256("\0".join([source, version, " ".join(FLAGS), _cpu_id()]).encode()).hexdigest()[:16]
    folder = cache_dir()
    target = folder / f"fused_conv-{key}.so"
    if target.exists():
        return target
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=folder)
    os.close(fd)
    try:
        sources = [str(p) for p in SOURCES if p.suffix == ".cpp"]
        done = subprocess.run([cxx, *FLAGS, *sources, "-o", tmp], capture_output=True, text=True, timeout=600)
        if done.returncode != 0:
            raise RuntimeError(f"{Path(cxx).name} failed: {(done.stderr or done.stdout).strip()}")
        os.replace(tmp, target)  # atomic: concurrent first uses each build, one file wins
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return target


def _load(path: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(path))
    if lib.mos4d_fused_abi() != ABI:
        raise RuntimeError(f"{path} has another ABI")
    for kind, args in _ARGS.items():
        for suffix in _SUFFIX.values():
            fn = getattr(lib, f"mos4d_{kind}_{suffix}")
            fn.argtypes, fn.restype = args, None
    return lib


def _table(table: torch.Tensor) -> torch.Tensor:
    return table if table.dtype == torch.int32 and table.is_contiguous() else table.int().contiguous()


def _gather_mm(src: torch.Tensor, weight: torch.Tensor, table: torch.Tensor, n_out: int,
               reverse: bool) -> torch.Tensor:
    """``out[o] = sum_k src[table[o, k']] @ weight[k]`` (``k' = K-1-k`` when ``reverse``)."""
    n_src, c_in = src.shape
    volume, _, c_out = weight.shape
    out = src.new_empty((n_out, c_out))
    table = _table(table)
    fn = getattr(library(), f"mos4d_gather_mm_{_SUFFIX[src.dtype]}")
    fn(src.data_ptr(), n_src, c_in, weight.data_ptr(), c_out, table.data_ptr(), n_out, volume, int(reverse),
       out.data_ptr(), torch.get_num_threads())
    return out


def forward(features: torch.Tensor, weight: torch.Tensor, kmap: KernelMap) -> torch.Tensor:
    """``out[o] = sum_k features[table[o, k]] @ weight[k]`` in one pass.

    Args:
        features: ``(kmap.n_in, C_in)`` float32 or float64 on the CPU.
        weight: ``(K, C_in, C_out)``, the features' dtype.
        kmap: the kernel map.

    Returns:
        ``(kmap.n_out, C_out)`` (a new tensor).
    """
    return _gather_mm(features.contiguous(), weight.contiguous(), kmap.table, kmap.n_out, False)


def backward(features: torch.Tensor, weight: torch.Tensor, grad_out: torch.Tensor, kmap: KernelMap,
             need_input: bool, need_weight: bool) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """Input and weight gradients, each in one pass (see the module doc).

    Returns:
        ``(grad_features or None, grad_weight or None)``.
    """
    features, grad_out = features.contiguous(), grad_out.contiguous()
    grad_in = grad_w = None
    if need_input:
        weight_t = weight.transpose(1, 2).contiguous()
        if kmap.symmetric:  # column K-1-k of the table is offset k seen from the input side
            grad_in = _gather_mm(grad_out, weight_t, kmap.table, kmap.n_in, True)
        else:
            grad_in = _gather_mm(grad_out, weight_t, kmap.transposed().table, kmap.n_in, False)
    if need_weight:
        n_in, c_in = features.shape
        volume, _, c_out = weight.shape
        grad_w = weight.new_empty((volume, c_in, c_out))
        table = _table(kmap.table)
        fn = getattr(library(), f"mos4d_weight_grad_{_SUFFIX[features.dtype]}")
        fn(features.data_ptr(), n_in, c_in, grad_out.data_ptr(), c_out, table.data_ptr(), kmap.n_out, volume,
           grad_w.data_ptr(), torch.get_num_threads())
    return grad_in, grad_w
