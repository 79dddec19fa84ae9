"""One-shot GPU check: the ``cuda`` tests, MinkUNet14 forward on a 10-scan HDL-64 window, the whole
``mos4d`` step and a training step, each figure printed with the card's name.

Run from the repository root on a machine with a CUDA GPU (nothing here fakes a figure: without
one it says so and exits 1)::

    python benchmarks/gpu.py [--repeats 20] [--skip-tests]

It works from a plain checkout too: when ``mos4d_bench.methods`` is not importable (the package
is not installed; ``methods/`` and ``baselines/`` install as ``mos4d_bench.methods`` and
``mos4d_bench.baselines``), it builds that layout from symbolic links in a temporary folder and
puts it first on the path, for itself and for the tests it runs. It needs gymnasium beside
torch and numpy; on a GPU machine without package registries carry the wheels
(``pip download --no-deps --only-binary=:all: -d .whl gymnasium farama-notifications`` for
the machine's Python, then ``pip install --no-index --no-deps --target /tmp/site .whl/*.whl``
and ``PYTHONPATH=/tmp/site``).

Figures (CUDA synchronised around every timed call; medians after warm-up):

1. ``pytest -m cuda``: the engine's layers, the 4DMOS network (MinkowskiEngine's reference
   logits, a training step's gradients), ``mos4d`` and ``lmnet`` on CUDA against the CPU.
2. MinkUNet14 forward on the 361k voxels of the window (the paper: 78 ms on an RTX A5000;
   goal <= 40 ms on an H100), and 4DMOS' forward from points (voxelization and slicing in).
3. The whole ``mos4d`` step (N = 10, voxel 0.1 m, random weights: latency does not depend on
   them) on a 15-scan sequence of the same street, split as the method times it.
4. A training step (forward, cross-entropy, backward, Adam) on the window: time and peak memory.

The last line is ``gpu=<card> cuda_tests=<passed>/<run> forward_ms=<ms> forward_points_ms=<ms>
mos4d_step_ms=<ms> mos4d_network_ms=<ms> train_step_ms=<ms> train_peak_mb=<MB>``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def package_path() -> str | None:
    """Make ``mos4d_bench`` importable from the checkout; the folder put on ``sys.path``, if one was needed."""
    try:
        import mos4d_bench.methods  # noqa: F401
        return None
    except ImportError:
        pass
    tree = Path(tempfile.mkdtemp(prefix="mos4d_bench_tree_")) / "mos4d_bench"
    tree.mkdir()
    for entry in (ROOT / "mos4d_bench").iterdir():
        (tree / entry.name).symlink_to(entry)
    (tree / "methods").symlink_to(ROOT / "methods")
    (tree / "baselines").symlink_to(ROOT / "baselines")
    for name in [m for m in sys.modules if m == "mos4d_bench" or m.startswith("mos4d_bench.")]:
        del sys.modules[name]
    sys.path.insert(0, str(tree.parent))
    return str(tree.parent)


EXTRA_PATH = package_path()
sys.path.insert(0, str(ROOT / "benchmarks"))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from _common import header, key_values, parse  # noqa: E402
from _lidar_window import lidar_scans, lidar_window, window_voxels  # noqa: E402

from mos4d_bench.method import SequenceInfo  # noqa: E402
from mos4d_bench.methods.mos4d.method import Mos4dMethod  # noqa: E402
from mos4d_bench.methods.mos4d.network import MinkUNet14, forward_points  # noqa: E402
from mos4d_bench.sparse import CoordinateManager, SparseTensor  # noqa: E402


def timed_ms(fn, repeats: int, warmup: int = 3) -> list[float]:
    for _ in range(warmup):
        fn()
    torch.cuda.synchronize()
    out = []
    for _ in range(repeats):
        torch.cuda.synchronize()
        t0 = time.perf_counter()
        fn()
        torch.cuda.synchronize()
        out.append((time.perf_counter() - t0) * 1e3)
    return out


def run_tests() -> tuple[int, int]:
    """``pytest -m cuda`` in a subprocess; (passed, run)."""
    env = dict(os.environ)
    if EXTRA_PATH:
        env["PYTHONPATH"] = os.pathsep.join(p for p in (EXTRA_PATH, env.get("PYTHONPATH")) if p)
    reference = ROOT / "shared" / "reference"
    if reference.is_dir():
        env.setdefault("MOS4D_REFERENCE_DIR", str(reference))
    cmd = [sys.executable, "-m", "pytest", "-m", "cuda", "-q", "-rs", "-p", "no:cacheprovider", str(ROOT / "tests")]
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    print(proc.stdout[-4000:])
    if proc.returncode not in (0, 5):
        print(proc.stderr[-2000:])
    passed = failed = 0
    for line in proc.stdout.splitlines()[-3:]:
        for word, count in zip(line.split()[1:], line.split()):
            if word.startswith("passed"):
                passed = int(count)
            elif word.startswith(("failed", "error")):
                failed += int(count)
    return passed, passed + failed


def voxel_tensor(voxels: torch.Tensor) -> SparseTensor:
    manager = CoordinateManager(4, voxels.device)
    manager.insert((1, 1, 1, 1), voxels)
    return SparseTensor.from_manager(torch.full((len(voxels), 1), 0.5, device=voxels.device), (1, 1, 1, 1), manager)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--skip-tests", action="store_true")
    args = parse(parser, quick={"repeats": 2, "skip_tests": True})
    if not torch.cuda.is_available():
        print("no CUDA GPU visible to torch: no GPU figures (nothing is estimated or faked)")
        if args.quick:  # CI's check that the script runs: no GPU is an answer, not a failure
            print("gpu=none")
            raise SystemExit(0)
        raise SystemExit(1)
    cuda = torch.device("cuda")
    card = torch.cuda.get_device_name(0)
    tag = f"[{card}]"
    header(f"torch {torch.__version__}, CUDA {torch.version.cuda}, {card}, "
           f"{torch.cuda.get_device_properties(0).total_memory / 2**30:.0f} GiB")
    passed = run = 0
    if not args.skip_tests:
        passed, run = run_tests()
        print(f"{tag} cuda tests: {passed} of {run} passed")

    points = lidar_window(10)
    voxels = window_voxels(points, 0.1, cuda)
    net = MinkUNet14().to(cuda).eval()
    print(f"{tag} window: {len(points)} points, {len(voxels)} voxels (10 scans, voxel 0.1 m)")
    with torch.inference_mode():
        fwd = timed_ms(lambda: net(voxel_tensor(voxels)), args.repeats)
        pts = torch.from_numpy(points).to(cuda)
        fwd_points = timed_ms(lambda: forward_points(net, pts, 0.1), args.repeats)
    print(f"{tag} MinkUNet14 forward on the voxels: median {statistics.median(fwd):.1f} ms (min {min(fwd):.1f}); "
          f"from points (voxelize + network + slice): {statistics.median(fwd_points):.1f} ms")

    with tempfile.TemporaryDirectory() as tmp:
        weights = Path(tmp) / "random.pt"
        torch.save({"state_dict": MinkUNet14().state_dict(), "config": {"voxel_size": 0.1}}, weights)
        method = Mos4dMethod(n_scans=10, weights=str(weights), device="cuda")
        scans = lidar_scans(15)
        method.reset(SequenceInfo("street", len(scans), 0.1, True))
        rows = []
        for i, (sensor_points, pose) in enumerate(scans):
            obs = {"points": np.c_[sensor_points, np.zeros(len(sensor_points), np.float32)], "pose": pose,
                   "timestamp": 0.1 * i, "scan_index": i}
            method.step(obs)  # its network stage ends with the logits on the host: synchronised
            if i >= 9:
                rows.append(dict(method.timing))
    step = [r["preprocess_ms"] + r["network_ms"] + r["fusion_ms"] for r in rows]
    split = {k: statistics.median(r[k] for r in rows) for k in ("preprocess_ms", "network_ms", "fusion_ms")}
    print(f"{tag} mos4d step, N=10, {statistics.median(r['voxels_in'] for r in rows):.0f} points per window: "
          f"median {statistics.median(step):.1f} ms = preprocess {split['preprocess_ms']:.1f} + network "
          f"{split['network_ms']:.1f} + fusion {split['fusion_ms']:.1f} ({len(rows)} full windows)")

    train_net = MinkUNet14().to(cuda).train()
    optimizer = torch.optim.Adam(train_net.parameters(), lr=1e-3)
    labels = torch.randint(0, 2, (len(points),), device=cuda)

    def train_step():
        logits = forward_points(train_net, pts, 0.1)
        loss = torch.nn.functional.cross_entropy(logits[:, 1:], labels)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    train_step()
    torch.cuda.synchronize()
    torch.cuda.reset_peak_memory_stats()
    base = torch.cuda.memory_allocated()
    train = timed_ms(train_step, max(3, args.repeats // 2), warmup=1)
    peak = (torch.cuda.max_memory_allocated() - base) / 2**20
    print(f"{tag} training step (forward from points, cross-entropy, backward, Adam): median "
          f"{statistics.median(train):.1f} ms, peak GPU memory above the model {peak:.0f} MiB")
    sys.stdout.flush()
    print(key_values(gpu=card.replace(" ", "_"), cuda_tests=f"{passed}/{run}", forward_ms=statistics.median(fwd),
                     forward_points_ms=statistics.median(fwd_points), mos4d_step_ms=statistics.median(step),
                     mos4d_network_ms=split["network_ms"], train_step_ms=statistics.median(train),
                     train_peak_mb=round(peak)))


if __name__ == "__main__":
    main()
