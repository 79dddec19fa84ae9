"""Every shipped method keeps what its `context` declares: a replay started where `replay_from` says gives,
from there on, the scores and revisions of a replay from the sequence's start (revalidation relies on it)."""

import pandas as pd
import pytest
import torch

from mos4d_bench.datasets import open_sequence
from mos4d_bench.method import make_method
from mos4d_bench.methods.mapmos.network import build_network
from mos4d_bench.methods.mapmos.settings import weights_bundle
from mos4d_bench.runner import run
from mos4d_bench.testing import write_toy_sequence

COUNTS = ["scan_index", "n_points", "tp_online", "fp_online", "fn_online", "tp_final", "fp_final", "fn_final"]
SPECS = ["static", "random:p=0.3", "oracle", "movable", "sceneflow", "sceneflow:refine=false", "lmnet", "freespace",
         "mos4d", "mos4d:strategy=window", "mos4d:strategy=latest", "mos4d:strategy=online",
         "mos4d:dt=0.2,strict=false",
         "semantic-movable:W=256,strict=false",  # its shipped model at a quarter of the width: fast enough for CI
         "mapmos:weights={mapmos}"]  # no weights are shipped: a small random network the fixture writes


@pytest.fixture(scope="module")
def sequence(tmp_path_factory):
    root = write_toy_sequence(tmp_path_factory.mktemp("replay"), "00", n_scans=14, n_points=1500)
    return open_sequence(root, "00")


@pytest.fixture(scope="module")
def mapmos_weights(tmp_path_factory):
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("mapmos") / "small.pt"
    torch.save(weights_bundle(build_network((4, 4, 8, 8, 8, 8, 4, 4), 4), {}), path)
    return path


@pytest.mark.parametrize("spec", SPECS)
def test_a_replay_from_where_the_method_says_equals_the_whole_replay(spec, sequence, tmp_path, one_thread,
                                                                     mapmos_weights):
    spec = spec.format(mapmos=mapmos_weights)
    whole = run(spec, sequence, out=tmp_path / "whole")
    assert whole["n_scans"] == len(sequence)
    full = pd.read_csv(tmp_path / "whole" / "per_scan.csv")[COUNTS]
    method = make_method(spec)
    starts = set()
    for position in (3, 7, 11):
        start = method.replay_from(position)
        assert 0 <= start <= position
        starts.add(start)
        run(method, sequence.slice(start, len(sequence)), out=tmp_path / f"from{start}")
        part = pd.read_csv(tmp_path / f"from{start}" / "per_scan.csv")[COUNTS]
        expected = full.iloc[position:].reset_index(drop=True)
        pd.testing.assert_frame_equal(part.iloc[position - start:].reset_index(drop=True), expected)
    if method.context is not None:  # a declared context lets a probe start mid-sequence
        assert max(starts) > 0
