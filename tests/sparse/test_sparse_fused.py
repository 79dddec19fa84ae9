"""The fused compiled CPU convolution against the pure-torch paths, its reference, and its fallback."""

from __future__ import annotations

import warnings

import pytest
import torch
from sparse_naive import random_coords

import mos4d_bench.sparse as sp
from mos4d_bench.sparse import functional, fused_conv

pytestmark = pytest.mark.usefixtures("one_thread")

needs_fused = pytest.mark.skipif(not fused_conv.available(), reason="the fused CPU convolution cannot be built here")

MAPS = [
    # kernel, stride, transposed
    ((3, 3, 3, 3), (1, 1, 1, 1), False),  # symmetric: the input gradient reads the table reversed
    ((2, 2, 2, 2), (1, 1, 1, 1), False),  # not symmetric: the transposed table
    ((5, 5, 5, 1), (1, 1, 1, 1), False),
    ((2, 2, 2, 1), (2, 2, 2, 1), False),
    ((3, 3, 3, 1), (2, 2, 2, 1), False),
    ((2, 2, 2, 1), (2, 2, 2, 1), True),
    ((3, 3, 3, 1), (2, 2, 2, 1), True),
]
# thin (dense kernels), vector widths (listed pairs), other widths (the generic loops)
WIDTHS = [(1, 8), (8, 8), (16, 8), (8, 16), (24, 16), (32, 64), (3, 5), (7, 33)]


def _kmap(kernel, stride, transposed, n=300, seed=3):
    coords = random_coords(n, 4, -5, 5, batches=2, seed=seed)
    x = sp.SparseTensor(coords, torch.zeros(coords.shape[0], 1))
    m = x.coordinate_manager
    if transposed:
        coarse, _ = m.conv_map(x.tensor_stride, stride, stride, (1,) * 4)
        return m.conv_transpose_map(coarse, kernel, stride, (1,) * 4)[1]
    return m.conv_map(x.tensor_stride, kernel, stride, (1,) * 4)[1]


def _run(monkeypatch, path, features, weight, kmap, need_input=True):
    """Output and gradients of one layer with a path forced (``fused``, ``projection`` or ``pairs``)."""
    monkeypatch.setattr(functional, "use_fused", lambda *args: path == "fused")
    monkeypatch.setattr(functional, "use_pairs", lambda *args: path == "pairs")
    f = features.clone().requires_grad_(need_input)
    w = weight.clone().requires_grad_(True)
    out = sp.sparse_conv(f, w, kmap)
    g = torch.randn(out.shape, dtype=out.dtype, generator=torch.Generator().manual_seed(1))
    (out * g).sum().backward()
    return out.detach(), f.grad, w.grad


@needs_fused
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("kernel,stride,transposed", MAPS)
def test_fused_matches_reference(monkeypatch, kernel, stride, transposed, dtype):
    kmap = _kmap(kernel, stride, transposed)
    eps = 1e-5 if dtype == torch.float32 else 1e-12
    gen = torch.Generator().manual_seed(sum(kernel))
    for c_in, c_out in WIDTHS:
        f = torch.randn(kmap.n_in, c_in, dtype=dtype, generator=gen)
        w = torch.randn(kmap.volume, c_in, c_out, dtype=dtype, generator=gen)
        fused = _run(monkeypatch, "fused", f, w, kmap)
        for path in ("projection", "pairs"):
            ref = _run(monkeypatch, path, f, w, kmap)
            for name, a, b in zip(("output", "input gradient", "weight gradient"), fused, ref):
                # sums of ~100 products in another order: an error relative to the tensor's scale
                scale = float(b.abs().max())
                assert torch.allclose(a, b, rtol=eps, atol=eps * scale), \
                    f"{name} vs {path} ({c_in}->{c_out}): {float((a - b).abs().max()):.3g} of {scale:.3g}"


@needs_fused
def test_fused_is_taken_and_needs_no_input_gradient(monkeypatch):
    kmap = _kmap((3, 3, 3, 3), (1, 1, 1, 1), False)
    f, w = torch.randn(kmap.n_in, 1), torch.randn(kmap.volume, 1, 8)
    assert functional._forward(f, w, kmap, keep=False)[1] == "fused"
    out, grad_in, grad_w = _run(monkeypatch, "fused", f, w, kmap, need_input=False)
    assert grad_in is None and grad_w.shape == w.shape
    ref = _run(monkeypatch, "projection", f, w, kmap, need_input=False)
    torch.testing.assert_close(out, ref[0])
    torch.testing.assert_close(grad_w, ref[2])


@needs_fused
def test_fused_does_not_depend_on_the_thread_count():
    kmap = _kmap((3, 3, 3, 3), (1, 1, 1, 1), False, n=3000)
    gen = torch.Generator().manual_seed(5)
    f, w = torch.randn(kmap.n_in, 16, generator=gen), torch.randn(kmap.volume, 16, 8, generator=gen)
    g = torch.randn(kmap.n_out, 8, generator=gen)
    results = []
    for threads in (1, 2):
        torch.set_num_threads(threads)
        kmap.fused_lists = None  # listed again with this many threads
        results.append((fused_conv.forward(f, w, kmap), *fused_conv.backward(f, w, g, kmap, True, True),
                        *fused_conv.pair_lists(kmap)))
    torch.set_num_threads(1)
    for a, b in zip(*results):
        assert torch.equal(a, b)


@needs_fused
@pytest.mark.parametrize("kernel,stride,transposed", MAPS[:2] + MAPS[-1:])
def test_pair_lists_list_the_table(kernel, stride, transposed):
    kmap = _kmap(kernel, stride, transposed, n=2000)
    start, idx, row = fused_conv.pair_lists(kmap)
    block, volume = fused_conv.library().mos4d_list_block(), kmap.volume
    assert fused_conv.pair_lists(kmap)[0] is start  # cached on the map
    assert len(start) == -(-kmap.n_out // block) * volume + 1 and int(start[-1]) == len(idx) == sum(kmap.counts)
    for b in range(0, kmap.n_out, block):
        rows = kmap.table[b:b + block]
        for c in range(volume):
            at = b // block * volume + c
            present = torch.nonzero(rows[:, c] < kmap.n_in).squeeze(1)
            lo, hi = int(start[at]), int(start[at + 1])
            assert torch.equal(row[lo:hi].long(), present) and torch.equal(idx[lo:hi], rows[present, c].int())


@needs_fused
def test_thin_layer_the_same_with_and_without_pair_lists():
    """The one-channel layer computes every slot of a map no layer has listed, else reads its lists: the same sums."""
    kmap = _kmap((3, 3, 3, 3), (1, 1, 1, 1), False, n=3000)
    gen = torch.Generator().manual_seed(7)
    f, w = torch.randn(kmap.n_in, 1, generator=gen), torch.randn(kmap.volume, 1, 8, generator=gen)
    every_slot = fused_conv.forward(f, w, kmap)
    assert kmap.fused_lists is None  # it did not list the map
    fused_conv.pair_lists(kmap)
    assert torch.equal(fused_conv.forward(f, w, kmap), every_slot)


@needs_fused
def test_fused_gradcheck():
    kmap = _kmap((3, 3, 3, 3), (1, 1, 1, 1), False, n=12, seed=11)
    assert functional.use_fused(torch.device("cpu"), torch.float64)
    f = torch.randn(kmap.n_in, 2, dtype=torch.float64, requires_grad=True)
    w = torch.randn(81, 2, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda a, b: sp.sparse_conv(a, b, kmap), (f, w))


def test_switched_off_by_the_environment(monkeypatch):
    monkeypatch.setenv(fused_conv.ENV, "0")
    assert not fused_conv.available() and not functional.use_fused(torch.device("cpu"), torch.float32)
    kmap = _kmap((3, 3, 3, 3), (1, 1, 1, 1), False)
    out, path, _ = functional._forward(torch.randn(kmap.n_in, 3), torch.randn(81, 3, 4), kmap, keep=False)
    assert path in ("projection", "pairs") and out.shape == (kmap.n_out, 4)


def test_other_dtypes_and_devices_take_the_reference():
    assert not fused_conv.supports(torch.device("cpu"), torch.float16)
    assert not fused_conv.supports(torch.device("meta"), torch.float32)


def test_without_a_compiler_one_warning_then_the_reference(monkeypatch):
    def no_compiler():
        raise RuntimeError("no C++ compiler found (set CXX)")

    monkeypatch.setattr(fused_conv, "_state", {})
    monkeypatch.setattr(fused_conv, "_compiler", no_compiler)
    with pytest.warns(RuntimeWarning, match="no fused CPU convolution .*no C\\+\\+ compiler"):
        assert fused_conv.library() is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # said once
        assert not fused_conv.available()
        kmap = _kmap((2, 2, 2, 1), (2, 2, 2, 1), False)
        f = torch.randn(kmap.n_in, 3, requires_grad=True)
        out = sp.sparse_conv(f, torch.randn(8, 3, 4), kmap)
        out.sum().backward()
    assert f.grad.shape == f.shape


@needs_fused
def test_builds_into_a_fresh_cache(monkeypatch, tmp_path):
    monkeypatch.setattr(fused_conv, "_state", {})
    monkeypatch.setenv("MOS4D_BENCH_CACHE", str(tmp_path))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert fused_conv.library() is not None
    built = list((tmp_path / "sparse-fused").glob("fused_conv-*.so"))
    assert len(built) == 1 and fused_conv._build() == built[0]  # the second use loads the cached file


def test_source_is_pinned():
    """A change to a C++ kernel must change fused_conv.py, which result fingerprints cover."""
    assert fused_conv.sources_sha256() == fused_conv.SOURCE_SHA256
    assert all(path.is_file() for path in fused_conv.SOURCES)
