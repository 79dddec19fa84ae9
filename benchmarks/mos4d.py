"""The ``mos4d`` step at N = 10 on full HDL-64 windows, split into preprocessing, network and fusion,
next to the sparse engine alone on the same voxels.

Runs the method on the cached synthetic validation sequence (urban, hdl64, ~125k points per
scan, 50 m range: about 1.2M points per window): preprocessing (buffer, transforms,
stacking), network (points to voxels, MinkUNet14, voxels back to points, logits out) and
fusion (Bayes filter and revisions), as the method times them. After each full-window step
the network alone runs on that window's voxels (a fresh coordinate manager: what
``benchmarks/sparse.py`` times), so the two are paired step by step.

``network_vs_engine`` = the method's network stage over the engine alone (goal <= 1: no
overhead around the engine), ``step_vs_network`` = the whole step over the network stage
(goal <= 1.2); medians of the per-step ratios. Without ``--weights`` a randomly initialised
network at ``--voxel`` (default 0.1 m, the paper's) is timed: the latency does not depend
on the weights' values.

    python benchmarks/mos4d.py [--scans 16] [--n-scans 10] [--voxel 0.1] [--weights PATH] [--device cpu]

The last line is ``network_vs_engine=<r> step_vs_network=<r> step_ms_p50=... network_ms_p50=...
engine_ms_p50=... preprocess_ms_p50=... fusion_ms_p50=... voxels=...``.
"""

# ruff: noqa: E402
import os

# Spinning OpenMP workers stall when the machine is shared and they are descheduled
# (a 2-thread forward took 40 s instead of 7 s at load 7): waiting threads sleep instead.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from _common import finish, header, paired_ratio, parse

from mos4d_bench.datasets import open_sequence
from mos4d_bench.method import SequenceInfo
from mos4d_bench.methods.mos4d.method import Mos4dMethod
from mos4d_bench.methods.mos4d.network import MinkUNet14
from mos4d_bench.sparse import CoordinateManager, SparseTensor, unique_rows, voxel_coordinates


def engine_forward(model: MinkUNet14, window_points: np.ndarray, voxel: float, device: str) -> tuple[float, int]:
    """Seconds of the network alone on the window's voxels (computed untimed, as forward_points does)."""
    pts = torch.from_numpy(window_points).to(device)
    pts5 = torch.cat([pts.new_zeros(len(pts), 1), pts], 1)
    coords = voxel_coordinates(pts5, (voxel, voxel, voxel, 1.0))
    voxels = coords[unique_rows(coords)[0]]
    manager = CoordinateManager(4, voxels.device)
    manager.insert((1, 1, 1, 1), voxels)
    x = SparseTensor.from_manager(torch.full((len(voxels), 1), 0.5, device=voxels.device), (1, 1, 1, 1), manager)
    t0 = time.perf_counter()
    with torch.inference_mode():
        model(x)
    if device.startswith("cuda"):
        torch.cuda.synchronize()
    return time.perf_counter() - t0, len(voxels)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=16,
                        help="scans of the sequence to run (the first N-1 fill the window)")
    parser.add_argument("--n-scans", type=int, default=10)
    parser.add_argument("--voxel", type=float, default=0.1)
    parser.add_argument("--weights", default=None)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--preset", default="default", help="the synthetic world's preset (tiny: small scans)")
    args = parse(parser, quick={"scans": 3, "n_scans": 2, "voxel": 0.2, "preset": "tiny"})
    header(f"torch {torch.__version__}, {torch.get_num_threads()} threads, device {args.device}, "
           f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY')}")
    seq = open_sequence("default", "08", format="synthetic", frames=(0, args.scans), preset=args.preset)
    tmp = tempfile.TemporaryDirectory()
    weights = args.weights
    if weights is None:
        weights = str(Path(tmp.name) / "random.pt")
        torch.save({"state_dict": MinkUNet14().state_dict(), "config": {"voxel_size": args.voxel}}, weights)
        label = f"random-init MinkUNet14 at voxel {args.voxel} m"
    else:
        label = weights
    # strict=False: the latency is measured at N scans whatever N the weights were trained with.
    method = Mos4dMethod(n_scans=args.n_scans, weights=weights, device=args.device, strict=False)
    method.reset(SequenceInfo(seq.name, len(seq), seq.scan_period, True, provenance=seq.provenance))
    rows = []
    for scan in seq:
        obs = {"points": scan.points4(), "pose": scan.pose, "timestamp": scan.timestamp, "scan_index": scan.index}
        method.step(obs)
        row = dict(method.timing)
        if len(method.buffer.scans) >= (args.n_scans - 1) * method.skip + 1:  # a full window
            engine_s, row["voxels"] = engine_forward(method.model, method.buffer.window().points,
                                                     method.voxel_size, args.device)
            row["engine_ms"] = engine_s * 1e3
            rows.append(row)
    if not rows:
        raise SystemExit(f"no full window in {args.scans} scans at N = {args.n_scans}")
    step = [r["preprocess_ms"] + r["network_ms"] + r["fusion_ms"] for r in rows]
    net = [r["network_ms"] for r in rows]
    print(f"mos4d N={args.n_scans} voxel={method.voxel_size} on {args.device}, weights: {label}")
    print(f"{len(rows)} full-window steps, {np.mean([r['voxels_in'] for r in rows]):.0f} points and "
          f"{np.mean([r['voxels'] for r in rows]):.0f} voxels per window")
    for key in ("preprocess_ms", "network_ms", "fusion_ms", "engine_ms"):
        vals = np.array([r[key] for r in rows])
        print(f"  {key:14s} p50 {np.median(vals):9.1f}  p99 {np.percentile(vals, 99):9.1f}")
    print(f"  {'step_ms':14s} p50 {np.median(step):9.1f}  p99 {np.percentile(step, 99):9.1f}")
    med = {k: statistics.median(r[k] for r in rows) for k in ("preprocess_ms", "network_ms", "fusion_ms", "engine_ms")}
    finish(network_vs_engine=paired_ratio(net, [r["engine_ms"] for r in rows]),
           step_vs_network=paired_ratio(step, net), step_ms_p50=float(np.median(step)),
           network_ms_p50=med["network_ms"], engine_ms_p50=med["engine_ms"],
           preprocess_ms_p50=med["preprocess_ms"], fusion_ms_p50=med["fusion_ms"],
           voxels=round(statistics.median(r["voxels"] for r in rows)))


if __name__ == "__main__":
    main()
