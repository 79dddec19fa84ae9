"""Reading speed of the SemanticKITTI reader next to a bare numpy read of the same files.

Writes a sequence of 120k-point scans with labels through the project's writer into a temp
folder, then reads every scan alternately with the reader (``open_sequence``: points,
remission, raw ids, MOS labels, pose, the checks) and with the minimal reference
(``np.fromfile`` of the ``.bin`` and the ``.label`` and the labels through the policy's
lookup table, nothing else), A, B, A, B, so that load drifts hit both alike. The page cache
is warm after the first pass: this measures the reader, not the disk.

The last line is ``ratio_vs_numpy=<r> scans_per_s=<s> numpy_scans_per_s=<s>``: ``r`` the
reader's scans/s over the reference's (the median over paired passes; goal >= 0.8).

    python benchmarks/io.py [--scans 100] [--points 120000] [--repeats 7] [--quick]
"""

import argparse
import statistics
import tempfile

import numpy as np
from _common import describe, finish, header, interleaved, paired_ratio, parse

from mos4d_bench.datasets import open_sequence
from mos4d_bench.datasets.base import SEMANTICKITTI_POLICY
from mos4d_bench.datasets.writer import SequenceWriter


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=100)
    parser.add_argument("--points", type=int, default=120_000)
    parser.add_argument("--repeats", type=int, default=7)
    args = parse(parser, quick={"scans": 3, "points": 5000, "repeats": 2})
    header()

    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as root:
        points = rng.normal(scale=20, size=(args.points, 3)).astype(np.float32)
        semantic = rng.choice(np.array([0, 40, 50, 252], np.uint16), args.points)
        with SequenceWriter(root, "00") as w:
            for i in range(args.scans):
                pose = np.eye(4)
                pose[0, 3] = i
                w.add(points, pose, 0.1 * i, remission=points[:, 0], semantic=semantic, instance=semantic)
        seq = open_sequence(root, "00")
        files = [(str(seq.source_files()[i]), str(seq._label_files[i])) for i in range(len(seq))]
        table = SEMANTICKITTI_POLICY._table  # the same lookup table the reader uses

        def reader() -> int:
            n_moving = 0
            for scan in seq:
                n_moving += int(np.count_nonzero(scan.labels == 1))
            return n_moving

        def bare_numpy() -> int:
            n_moving = 0
            for scan_file, label_file in files:
                np.fromfile(scan_file, dtype=np.float32).reshape(-1, 4)
                labels = table[np.fromfile(label_file, dtype=np.uint32) & 0xFFFF]
                n_moving += int(np.count_nonzero(labels == 1))
            return n_moving

        assert reader() == bare_numpy()
        times = interleaved({"reader": reader, "numpy": bare_numpy}, args.repeats)
    per_scan = {k: [t / args.scans for t in v] for k, v in times.items()}
    print(f"{args.scans} scans x {args.points} points ({args.points * 20 / 1e6:.1f} MB per scan incl. labels), "
          f"{args.repeats} interleaved passes each")
    print(describe("reader (open_sequence) per scan", per_scan["reader"]))
    print(describe("bare numpy (fromfile + label lookup) per scan", per_scan["numpy"]))
    ratio = paired_ratio(times["numpy"], times["reader"])  # scans/s ratio = inverse time ratio
    finish(ratio_vs_numpy=ratio, scans_per_s=1.0 / statistics.median(per_scan["reader"]),
           numpy_scans_per_s=1.0 / statistics.median(per_scan["numpy"]))


if __name__ == "__main__":
    main()
