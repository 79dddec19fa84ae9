"""The `synthetic` dataset: generated once into the cache, opened by name, never half-written."""

import pytest

from mos4d_bench.datasets import DATASETS, open_sequence, synthetic
from mos4d_bench.sim.world import WORLD_VERSION


@pytest.fixture()
def micro(monkeypatch, tmp_path):
    monkeypatch.setenv("MOS4D_BENCH_CACHE", str(tmp_path / "cache"))
    monkeypatch.setitem(synthetic.PRESETS, "micro", {"n_scans": 2, "test_scans": 3, "azimuth": 64, "seed": 0})
    monkeypatch.setattr(synthetic, "SPLITS", {"train": ("00",), "val": ("08",), "test": ("11",)})
    return tmp_path / "cache"


def test_registered():
    assert DATASETS["synthetic"] == "mos4d_bench.datasets.synthetic:SyntheticSequence"
    assert set(synthetic.PRESETS) >= {"default", "tiny"}
    assert synthetic.SPLITS == {"train": ("00", "01", "02", "03"), "val": ("08",), "test": ("11", "12", "13", "14")}
    assert synthetic.scans_per_sequence("default") == {**dict.fromkeys(("00", "01", "02", "03", "08"), 100),
                                                       **dict.fromkeys(("11", "12", "13", "14"), 200)}


def test_default_root_generates_once_into_the_cache(micro, monkeypatch):
    root = synthetic.default_root("urban", "vlp16", preset="micro", progress=False)
    assert root == micro / "synthetic" / f"micro-urban-vlp16-w{WORLD_VERSION}-s{synthetic.LAYOUT_VERSION}"
    assert (root / synthetic.COMPLETE).is_file()
    assert sorted(p.name for p in (root / "sequences").iterdir()) == ["00", "08", "11"]
    assert len(list((root / "sequences" / "11" / "velodyne").glob("*.bin"))) == 3  # the test split is longer
    assert len(list((root / "sequences" / "08" / "velodyne").glob("*.bin"))) == 2
    assert not list(root.parent.glob("*.tmp-*"))

    def fail(*args, **kwargs):
        raise AssertionError("regenerated a cached dataset")

    monkeypatch.setattr("mos4d_bench.sim.simulate", fail)
    assert synthetic.default_root("urban", "vlp16", preset="micro") == root


def test_open_sequence_by_name(micro):
    seq = open_sequence("park-vlp16", "08", format="synthetic", preset="micro")
    assert len(seq) == 2 and seq.provenance["format"] == "synthetic"
    assert seq.provenance["meta"]["domain"] == "park" and seq.provenance["meta"]["sensor"] == "vlp16"
    assert "speed" in seq[0].extras
    by_folder = open_sequence(seq.folder.parents[1], "08", format="synthetic")
    assert len(by_folder) == 2


def test_bad_names_say_what_is_known(micro):
    with pytest.raises(ValueError, match="default, tiny, or .tiny-.DOMAIN.-SENSOR. with DOMAIN one of urban, park"):
        open_sequence("mars", "08", format="synthetic", preset="micro")
    with pytest.raises(ValueError, match="unknown preset"):
        synthetic.default_root(preset="huge")


def test_interrupted_generation_leaves_no_dataset(micro, monkeypatch):
    def boom(out, **kwargs):
        (out / "sequences" / "00").mkdir(parents=True)
        raise KeyboardInterrupt

    monkeypatch.setattr("mos4d_bench.sim.simulate", boom)
    with pytest.raises(KeyboardInterrupt):
        synthetic.default_root("urban", "vlp16", preset="micro")
    assert not list((micro / "synthetic").glob("*"))


def test_simulate_writes_a_presets_sequences_scan_for_scan_so_a_larger_split_holds_its_test_split(micro, tmp_path):
    # synthetic-benchmark-large-v1 relies on this: `mos4d-bench simulate --sequences 11-58` with the
    # default preset's length, seed and azimuth holds Table I's sequences 11-14 byte for byte.
    from typer.testing import CliRunner

    from mos4d_bench.cli import app

    cached = synthetic.default_root("urban", "vlp16", preset="micro", progress=False)
    params = synthetic.PRESETS["micro"]
    res = CliRunner().invoke(app, ["simulate", str(tmp_path / "large"), "--sensor", "vlp16", "--sequences", "10-12",
                                   "--scans", str(params["test_scans"]), "--azimuth", str(params["azimuth"]),
                                   "--seed", str(params["seed"]), "-q"])
    assert res.exit_code == 0, res.output
    large = tmp_path / "large" / "sequences"
    assert sorted(p.name for p in large.iterdir()) == ["10", "11", "12"]
    for name in ("velodyne/000002.bin", "labels/000002.label", "poses.txt", "times.txt"):
        assert (large / "11" / name).read_bytes() == (cached / "sequences" / "11" / name).read_bytes()
    assert (large / "10" / "poses.txt").read_bytes() != (large / "11" / "poses.txt").read_bytes()
    res = CliRunner().invoke(app, ["simulate", str(tmp_path / "bad"), "--sequences", "12-10", "-q"])
    assert res.exit_code == 2 and "sequence range '12-10' runs backwards" in res.output
