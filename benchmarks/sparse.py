"""The mos4d_bench.sparse engine: MinkUNet14 forward next to spconv, and the cost of a training step.

Measured side by side in one process, interleaved (A, B, A, B), never asserted:

1. Forward of the 4DMOS MinkUNet14 on a 10-scan HDL-64 window (about 100k points per scan,
   361k voxels at 0.1 m) on the same voxels as spconv 2.3.8's CPU build running the same
   layer shapes, with 2 torch threads (the headline) and with 1.
2. A training step (forward + backward of the network, cross-entropy on the voxels) next
   to the inference forward (``no_grad``) on the same window: ``train_ratio`` = step time /
   forward time, and the step's peak memory above the process before it (RSS on CPU,
   allocated memory on CUDA). The same on the subsampled training window of earlier
   issues (20k points per scan, 127k voxels) for context. spconv's CPU backward is tried
   and its error reported.
3. The same on CUDA when a GPU is there (``benchmarks/gpu.py`` is the one-shot GPU script).

On a CPU the engine's default is its fused compiled path (``mos4d_bench.sparse.fused_conv``); the
pure-torch reference engine (``MOS4D_SPARSE_FUSED=0``) runs interleaved beside it in sections 1
and 2, so that both are measured under the same load.

The last line is ``ratio_vs_spconv=<r> ratio_vs_spconv_1thread=<r> train_ratio=<r>
train_ratio_1thread=<r> train_peak_mb=<MB> forward_s=<s> train_step_s=<s>`` for the default
engine, then ``fused=<yes|no>``, the reference's ``ratio_vs_spconv_reference``,
``ratio_vs_spconv_1thread_reference``, ``train_ratio_reference``,
``train_ratio_1thread_reference``, ``forward_s_reference``, ``train_step_s_reference`` and
``fused_speedup`` (reference forward over fused, paired) (CPU, 2 threads unless named; goals:
ratio <= 0.3, train_ratio <= 2.0). On a machine shared by other jobs, a
second thread can make every figure slower (each parallel region waits for the other thread
to be scheduled): the 1-thread figures are the steadier ones there.

Usage: ``python benchmarks/sparse.py [--repeats 3] [--quick]``
"""

# ruff: noqa: E402
from __future__ import annotations

import os

# Spinning OpenMP workers stall when the machine is shared and they are descheduled (a 2-thread
# forward took 40 s instead of 7 s at load 7): waiting threads sleep instead.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import contextlib
import gc
import math
import statistics

import torch
from _common import PeakRSS, Quiet, describe, finish, header, interleaved, paired_ratio
from _lidar_window import lidar_window, subsample, window_voxels
from _spconv_twin import spconv_input, spconv_twin

from mos4d_bench.methods.mos4d.network import MinkUNet14
from mos4d_bench.sparse import CoordinateManager, SparseTensor, fused_conv
from mos4d_bench.sparse.workspace import workspace


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


@contextlib.contextmanager
def reference_engine():
    """The pure-torch engine (the fused path switched off) inside the block."""
    before = os.environ.get(fused_conv.ENV)
    os.environ[fused_conv.ENV] = "0"
    try:
        yield
    finally:
        if before is None:
            del os.environ[fused_conv.ENV]
        else:
            os.environ[fused_conv.ENV] = before


def with_reference(fn):
    """``fn`` run on the reference engine."""
    def run():
        with reference_engine():
            fn()
    return run


def voxel_tensor(voxels: torch.Tensor) -> SparseTensor:
    """The network's input on given voxels, in a fresh coordinate manager (no cached maps)."""
    manager = CoordinateManager(4, voxels.device)
    stride = (1, 1, 1, 1)
    manager.insert(stride, voxels)
    return SparseTensor.from_manager(torch.full((len(voxels), 1), 0.5, device=voxels.device), stride, manager)


def forward_runs(net: MinkUNet14, voxels: torch.Tensor, device: torch.device) -> dict:
    """Callables for ours and spconv's inference forward on the same voxels (spconv's only if importable)."""
    net.eval()

    def ours():
        with torch.no_grad():
            net(voxel_tensor(voxels))
        sync(device)

    runs = {"ours": ours}
    if device.type == "cpu" and fused_conv.available():
        runs["reference"] = with_reference(ours)
    try:
        twin = spconv_twin().to(device).eval()
        with torch.no_grad():
            twin(spconv_input(voxels, device))

        def spconv():
            with torch.no_grad():
                twin(spconv_input(voxels, device))
            sync(device)

        runs["spconv"] = spconv
    except Exception as exc:  # noqa: BLE001 - report any import or runtime failure
        first = str(exc).splitlines()[0] if str(exc) else ""
        print(f"[{device.type}] spconv unavailable: {type(exc).__name__}: {first}")
    return runs


def forward_section(voxels: torch.Tensor, device: torch.device, repeats: int,
                    threads: int | None) -> dict[str, float]:
    """Ours over spconv (median of interleaved pairs; nan without spconv), our median forward s, and the
    same for the reference engine where the fused path runs (nan otherwise), with the fused speed-up."""
    if threads:
        torch.set_num_threads(threads)
    tag = f"[{device.type}{'' if threads is None else f', {threads} thread' + ('s' if threads > 1 else '')}]"
    runs = forward_runs(MinkUNet14().to(device), voxels, device)
    times = interleaved(runs, repeats)
    engine = "fused" if "reference" in times else "pure-torch"
    print(tag + " " + describe(f"mos4d_bench.sparse MinkUNet14 forward ({engine}), {len(voxels)} voxels",
                               times["ours"], "s", 1))
    out = {"ratio": math.nan, "forward_s": statistics.median(times["ours"]), "ratio_reference": math.nan,
           "forward_s_reference": math.nan, "speedup": math.nan}
    if "reference" in times:
        print(tag + " " + describe("the same, pure-torch reference engine", times["reference"], "s", 1))
        out["forward_s_reference"] = statistics.median(times["reference"])
        out["speedup"] = paired_ratio(times["reference"], times["ours"])
        print(f"{tag} fused speed-up (reference/fused): {out['speedup']:.3f}")
    if "spconv" not in times:
        return out
    print(tag + " " + describe("spconv 2.3.8, same layers, same voxels", times["spconv"], "s", 1))
    out["ratio"] = paired_ratio(times["ours"], times["spconv"])
    print(f"{tag} ratio ours/spconv: {out['ratio']:.3f} (median of {repeats} interleaved pairs)")
    if "reference" in times:
        out["ratio_reference"] = paired_ratio(times["reference"], times["spconv"])
        print(f"{tag} ratio reference/spconv: {out['ratio_reference']:.3f}")
    return out


def training_section(voxels: torch.Tensor, device: torch.device, repeats: int,
                     label: str) -> tuple[float, float, float, float, float]:
    """``(train_ratio, peak MiB of a step, median step s, the reference engine's train_ratio and median
    step s)`` of a step over the inference forward on one window (the reference's nan where it is the default)."""
    net = MinkUNet14().to(device)
    labels = torch.randint(1, 3, (len(voxels),), device=device)

    def forward():
        net.eval()
        with torch.no_grad():
            net(voxel_tensor(voxels))
        sync(device)

    def step():
        net.train()
        logits = net(voxel_tensor(voxels)).features
        torch.nn.functional.cross_entropy(logits[:, 1:], labels - 1).backward()
        net.zero_grad(set_to_none=True)
        sync(device)

    workspace.clear()  # the engine's scratch buffers count in the peak
    gc.collect()
    if device.type == "cuda":
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats()
        base = torch.cuda.memory_allocated()
    with PeakRSS() as mem:
        step()
    peak = (torch.cuda.max_memory_allocated() - base) / 2**20 if device.type == "cuda" else mem.above_start_mb
    runs = {"forward": forward, "step": step}
    if device.type == "cpu" and fused_conv.available():
        runs.update({"reference forward": with_reference(forward), "reference step": with_reference(step)})
    times = interleaved(runs, repeats, warmup=0)
    ratio = paired_ratio(times["step"], times["forward"])
    tag = f"[{device.type}, {torch.get_num_threads()} threads] {label}, {len(voxels)} voxels:"
    print(tag, describe("forward (no_grad)", times["forward"], "s", 1))
    print(tag, describe("training step (forward + backward)", times["step"], "s", 1))
    kind = "allocated GPU memory" if device.type == "cuda" else "RSS"
    print(f"{tag} train_ratio {ratio:.3f}; peak {kind} of a step above the process before it {peak:.0f} MiB "
          f"(engine workspace {workspace.nbytes() / 2**20:.0f} MiB of it)")
    ratio_ref = step_ref = math.nan
    if "reference step" in times:
        ratio_ref = paired_ratio(times["reference step"], times["reference forward"])
        step_ref = statistics.median(times["reference step"])
        print(tag, describe("reference engine: forward (no_grad)", times["reference forward"], "s", 1))
        print(tag, describe("reference engine: training step", times["reference step"], "s", 1))
        print(f"{tag} reference engine: train_ratio {ratio_ref:.3f}")
    return ratio, peak, statistics.median(times["step"]), ratio_ref, step_ref


def spconv_backward(voxels: torch.Tensor, device: torch.device) -> None:
    try:
        twin = spconv_twin().to(device).train()
        out = twin(spconv_input(voxels, device))
        with Quiet():  # spconv dumps its pair tables to stdout when it fails
            out.sum().backward()
        sync(device)
        print(f"[{device.type}] spconv forward+backward ran")
    except Exception as exc:  # noqa: BLE001
        msg = str(exc).splitlines()[0] if str(exc) else ""
        print(f"[{device.type}] spconv forward+backward fails (cannot train here): {type(exc).__name__}: {msg}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scans", type=int, default=10)
    parser.add_argument("--voxel", type=float, default=0.1)
    parser.add_argument("--train-points", type=int, default=20000,
                        help="points per scan of the subsampled training window (context figure)")
    parser.add_argument("--quick", action="store_true", help="a small window, 2 repeats (a smoke run)")
    args = parser.parse_args(argv)
    repeats = 2 if args.quick else args.repeats
    threads = torch.get_num_threads()
    header(f"torch {torch.__version__}, {threads} torch threads by default, "
           f"cuda {'yes' if torch.cuda.is_available() else 'no'}, OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}")
    points = lidar_window(args.scans, azimuths=400 if args.quick else 1600)
    voxels = window_voxels(points, args.voxel)
    train_voxels = window_voxels(subsample(points, args.train_points), args.voxel)
    print(f"window: {len(points)} points, {len(voxels)} voxels (voxel {args.voxel} m, {args.scans} scans); "
          f"training window {len(train_voxels)} voxels")
    cpu = torch.device("cpu")
    fused = fused_conv.available()  # builds the fused kernels (once, cached) before anything is timed
    print(f"[cpu] engine: {'fused compiled path, the pure-torch reference beside it' if fused else 'pure torch'}")
    two = forward_section(voxels, cpu, repeats, 2)
    one = forward_section(voxels, cpu, repeats, 1)
    torch.set_num_threads(2)
    train_ratio, peak, step_s, train_ratio_ref, step_s_ref = training_section(
        voxels, cpu, repeats, "the forward's window")
    training_section(train_voxels, cpu, repeats, "subsampled training window")
    torch.set_num_threads(1)
    train_ratio_1, _, _, train_ratio_1_ref, _ = training_section(voxels, cpu, repeats, "the forward's window")
    torch.set_num_threads(2)
    spconv_backward(train_voxels, cpu)
    torch.set_num_threads(threads)
    if torch.cuda.is_available():
        cuda = torch.device("cuda")
        forward_section(voxels.to(cuda), cuda, repeats, None)
        training_section(voxels.to(cuda), cuda, repeats, "the forward's window")
    else:
        print("[cuda] no GPU here: GPU figures not measured (benchmarks/gpu.py measures them where there is one)")
    finish(ratio_vs_spconv=two["ratio"], ratio_vs_spconv_1thread=one["ratio"], train_ratio=train_ratio,
           train_ratio_1thread=train_ratio_1, train_peak_mb=round(peak), forward_s=two["forward_s"],
           train_step_s=step_s, fused="yes" if fused else "no", ratio_vs_spconv_reference=two["ratio_reference"],
           ratio_vs_spconv_1thread_reference=one["ratio_reference"], train_ratio_reference=train_ratio_ref,
           train_ratio_1thread_reference=train_ratio_1_ref, forward_s_reference=two["forward_s_reference"],
           train_step_s_reference=step_s_ref, fused_speedup=two["speedup"])


if __name__ == "__main__":
    main()
