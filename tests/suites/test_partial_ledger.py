"""The ledger of finished sequences (`NAME.partial/`): a sequence taken back from one suite's ledger and
given to a new version of the suite is written to that version's ledger too, not skipped as its own."""

import gzip
import json
import shutil

from mos4d_bench.suites import load_suite, run_suite
from mos4d_bench.suites.partial import ledger_dir, restore_partial, write_partial
from mos4d_bench.testing import write_toy_sequence


def _suite(root, version):
    path = root.parent / f"ledger-v{version}.toml"
    path.write_text(f'name = "ledger"\nversion = {version}\n[dataset]\nroot = "{root}"\nsequences = ["00", "01"]\n'
                    '[evaluation]\nmax_range = 40.0\n[[methods]]\nname = "oracle"\n')
    return load_suite(path)


def _read(path):
    return json.loads(gzip.decompress(path.read_bytes()))


def test_a_restored_sequence_given_to_a_new_version_enters_its_ledger(tmp_path):
    root = tmp_path / "data"
    write_toy_sequence(root, "00", n_scans=5, n_points=300)
    write_toy_sequence(root, "01", n_scans=4, n_points=250, seed=4)
    v1, v2, out = _suite(root, 1), _suite(root, 2), tmp_path / "leaderboard"
    assert ledger_dir(out, v1.stem) != ledger_dir(out, v2.stem)
    partial = {"oracle": "partial 1/2 sequences"}
    run_suite(v1, tmp_path / "runs" / "v1", sequences=["00"])
    assert write_partial(v1, partial, tmp_path / "runs" / "v1", out) == 1
    first = ledger_dir(out, v1.stem) / "oracle" / "seq_00.json.gz"
    # A fresh machine takes it back from v1's ledger ...
    assert restore_partial(v1, tmp_path / "clone" / "v1", out) == 1
    restored = json.loads((tmp_path / "clone" / "v1" / "oracle" / "seq_00" / "summary.json").read_text())
    assert "restored" in restored
    assert write_partial(v1, partial, tmp_path / "clone" / "v1", out) == 1  # its own: left as committed
    # ... and gives v1's run folder to v2: v2's ledger gets the sequence, without the restore mark.
    shutil.copytree(tmp_path / "clone" / "v1", tmp_path / "clone" / "v2")
    assert write_partial(v2, partial, tmp_path / "clone" / "v2", out) == 1
    second = _read(ledger_dir(out, v2.stem) / "oracle" / "seq_00.json.gz")
    assert "restored" not in second["summary"]
    assert second["summary"] == _read(first)["summary"] and second["per_scan"] == _read(first)["per_scan"]
