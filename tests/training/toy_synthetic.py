"""A synthetic benchmark cache made of toy sequences, one per sensor, so that ``tiny-urban-SENSOR`` names
resolve in seconds (the randomised trainers' ``sensors`` open such names)."""

import json
from pathlib import Path

from mos4d_bench.datasets.synthetic import COMPLETE, cached_root
from mos4d_bench.testing import write_toy_sequence

# Each toy sensor: its scan period (the synthetic HDL-32E runs at 20 Hz) and a small range image.
SENSORS = {"hdl64": {"scan_period": 0.1, "beams": 64, "azimuth": 128},
           "hdl32": {"scan_period": 0.05, "beams": 32, "azimuth": 128},
           "vlp16": {"scan_period": 0.1, "beams": 16, "azimuth": 128}}


def write_toy_synthetic(cache: Path, sensors=tuple(SENSORS), n_scans: int = 12, n_points: int = 1500) -> None:
    """Toy sequences 00, 01 (train) and 08 (val) of ``tiny-urban-SENSOR`` for each sensor under ``cache``
    (point ``$MOS4D_BENCH_CACHE`` there)."""
    for sensor in sensors:
        facts = SENSORS[sensor]
        root = Path(cache) / "synthetic" / cached_root("urban", sensor, "tiny").name  # as under $MOS4D_BENCH_CACHE
        for seed, (name, speed) in enumerate((("00", 12.0), ("01", 0.0), ("08", 12.0))):
            write_toy_sequence(root, name, n_scans=n_scans, n_points=n_points, seed=seed + 10 * len(sensor),
                               box_speed=speed, scan_period=facts["scan_period"])
            meta = {"generator": "toy", "domain": "urban", "sensor": sensor, **facts}
            (root / "sequences" / name / "meta.json").write_text(json.dumps(meta))
        (root / COMPLETE).write_text(json.dumps({"preset": "tiny", "sensor": sensor}))

