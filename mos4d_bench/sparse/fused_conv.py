"""The fused path of a sparse convolution on a CPU: one compiled pass per layer.

For every output row the kernel (``fused_conv.cpp`` beside this file) multiplies each
present input row of its neighbourhood by ``W[k]`` and accumulates into a private buffer,
offsets in ascending order, then writes the row once: no projection buffer over absent
slots (the projection path's cost), no per-offset gather and scatter through memory (the
pair path's), no atomics. Rows are taken 128 at a time, offset by offset, so that ``W[k]``
stays in cache for the block; the inner row-times-matrix is compiled per output width
(8-96 channels) so that its accumulators live in vector registers. The pairs come from the
map's pair lists (:func:`pair_lists`: per block of 128 rows and per offset, the present
slots of the table), listed once per map and cached on it, so that every layer sharing the
map, forward and backward, reads 5 bytes per pair instead of the whole table and lists
nothing. The one-channel first layer, whose 125-offset map no other layer shares, computes
every slot of its table instead (an absent input read as zeros; the same sums), which costs
less than listing it once.

Backward (``fused_grad.cpp``): both gradients in one pass over the input rows, from the pair
lists seen from the input side (a symmetric map's own, offsets reversed; else the transposed
map's): each gathered ``g_o`` feeds the input gradient ``g_o W[k]^T`` and the weight gradient
``x_i^T g_o`` while it is in cache. The weight gradient is a partial sum per chunk of rows,
the chunks added in a fixed order. A layer whose input needs no gradient (the first) computes
the weight gradient alone, over its table. No result depends on the thread count. Summation
per output row is offset by offset, ascending, as in the projection path's gather, so results
differ from the pure-torch paths only by the order within each product (last bits of
float32).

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
SOURCE_SHA256 = "bb93467659a3f92e44a75b297a3406ae5cb16310ef2e513cc71bbff0d9cb1e43"
FLAGS = ("-O3", "-march=native", "-fopenmp", "-fPIC", "-shared", "-std=c++17")
ENV = "MOS4D_SPARSE_FUSED"
ABI = 2  # mos4d_fused_abi() of a library this module can call

_P, _I64, _INT = ctypes.c_void_p, ctypes.c_int64, ctypes.c_int
_ARGS = {  # per dtype (a _f32 and a _f64 function each)
    "gather_is_dense": ([_INT, _INT], _INT),
    "gather_dense": ([_P, _I64, _INT, _P, _INT, _P, _I64, _INT, _INT, _P, _INT], None),
    "gather_lists": ([_P, _INT, _P, _INT, _P, _P, _P, _I64, _INT, _INT, _P, _INT], None),
    "weight_grad": ([_P, _I64, _INT, _P, _INT, _P, _I64, _INT, _P, _INT], None),
    "conv_backward": ([_P, _I64, _INT, _P, _INT, _P, _P, _P, _P, _INT, _INT, _P, _P, _INT], None),
}
_LIST_ARGS = {  # dtype-free
    "list_block": ([], _I64),
    "list_count": ([_P, _I64, _INT, _I64, _P, _INT], _I64),
    "list_fill": ([_P, _I64, _INT, _I64, _P, _P, _P, _INT], None),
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
    names = [(f"mos4d_{kind}_{suffix}", sig) for kind, sig in _ARGS.items() for suffix in _SUFFIX.values()]
    for name, (args, result) in names + [(f"mos4d_{kind}", sig) for kind, sig in _LIST_ARGS.items()]:
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, result
    return lib


def _table(table: torch.Tensor) -> torch.Tensor:
    return table if table.dtype == torch.int32 and table.is_contiguous() else table.int().contiguous()


def pair_lists(kmap: KernelMap) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(start, idx, row)``: the present slots of ``kmap.table`` per block of rows and per column
    (the layout is in ``fused_conv.h``), listed on first use and cached on the map, so that the
    forward and backward of every layer sharing it read them instead of the table."""
    if kmap.fused_lists is None:
        lib, threads = library(), torch.get_num_threads()
        table = _table(kmap.table)
        blocks = -(-kmap.n_out // lib.mos4d_list_block())
        start = torch.empty(blocks * kmap.volume + 1, dtype=torch.int64)
        total = lib.mos4d_list_count(table.data_ptr(), kmap.n_out, kmap.volume, kmap.n_in, start.data_ptr(), threads)
        idx, row = torch.empty(total, dtype=torch.int32), torch.empty(total, dtype=torch.uint8)
        lib.mos4d_list_fill(table.data_ptr(), kmap.n_out, kmap.volume, kmap.n_in, start.data_ptr(), idx.data_ptr(),
                            row.data_ptr(), threads)
        kmap.fused_lists = (start, idx, row)
    return kmap.fused_lists


def _gather_mm(src: torch.Tensor, weight: torch.Tensor, kmap: KernelMap, reverse: bool) -> torch.Tensor:
    """``out[o] = sum_k src[table[o, k']] @ weight[k]`` over ``kmap``'s table (``k' = K-1-k`` when ``reverse``)."""
    n_src, c_in = src.shape
    volume, _, c_out = weight.shape
    out = src.new_empty((kmap.n_out, c_out))
    lib, suffix, threads = library(), _SUFFIX[src.dtype], torch.get_num_threads()
    # thin, and no layer has listed this map yet: every slot of the table (the same sums)
    if kmap.fused_lists is None and getattr(lib, f"mos4d_gather_is_dense_{suffix}")(c_in, c_out):
        table = _table(kmap.table)
        getattr(lib, f"mos4d_gather_dense_{suffix}")(src.data_ptr(), n_src, c_in, weight.data_ptr(), c_out,
                                                    table.data_ptr(), kmap.n_out, volume, int(reverse),
                                                    out.data_ptr(), threads)
    else:
        start, idx, row = pair_lists(kmap)
        getattr(lib, f"mos4d_gather_lists_{suffix}")(src.data_ptr(), c_in, weight.data_ptr(), c_out, start.data_ptr(),
                                                    idx.data_ptr(), row.data_ptr(), kmap.n_out, volume, int(reverse),
                                                    out.data_ptr(), threads)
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
    return _gather_mm(features.contiguous(), weight.contiguous(), kmap, False)


def backward(features: torch.Tensor, weight: torch.Tensor, grad_out: torch.Tensor, kmap: KernelMap,
             need_input: bool, need_weight: bool) -> tuple[torch.Tensor | None, torch.Tensor | None]:
    """Input and weight gradients (see the module doc): both in one pass over the input rows, or the
    one that is needed.

    Returns:
        ``(grad_features or None, grad_weight or None)``.
    """
    features, grad_out = features.contiguous(), grad_out.contiguous()
    n_in, c_in = features.shape
    volume, _, c_out = weight.shape
    grad_in = grad_w = None
    if need_input:
        weight_t = weight.transpose(1, 2).contiguous()
        # the map from the input side: a symmetric map itself, offsets reversed (column K-1-k is
        # offset k seen from the input), else the transposed map
        side, reverse = (kmap, True) if kmap.symmetric else (kmap.transposed(), False)
        if not need_weight:
            return _gather_mm(grad_out, weight_t, side, reverse), None
        grad_in = features.new_empty((n_in, c_in))
        grad_w = weight.new_empty((volume, c_in, c_out))
        start, idx, row = pair_lists(side)
        fn = getattr(library(), f"mos4d_conv_backward_{_SUFFIX[features.dtype]}")
        fn(features.data_ptr(), n_in, c_in, grad_out.data_ptr(), c_out, weight_t.data_ptr(), start.data_ptr(),
           idx.data_ptr(), row.data_ptr(), volume, int(reverse), grad_in.data_ptr(), grad_w.data_ptr(),
           torch.get_num_threads())
        return grad_in, grad_w
    if need_weight:
        grad_w = weight.new_empty((volume, c_in, c_out))
        table = _table(kmap.table)
        fn = getattr(library(), f"mos4d_weight_grad_{_SUFFIX[features.dtype]}")
        fn(features.data_ptr(), n_in, c_in, grad_out.data_ptr(), c_out, table.data_ptr(), kmap.n_out, volume,
           grad_w.data_ptr(), torch.get_num_threads())
    return grad_in, grad_w
