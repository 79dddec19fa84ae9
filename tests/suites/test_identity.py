"""A cell's fingerprint: inputs named by its parameters count, a method's own output cache does not."""

from mos4d_bench.suites.identity import cell_fingerprint


def test_a_cache_folder_is_a_memo_but_a_prediction_folder_is_an_input(tmp_path):
    cache = tmp_path / "mos4d-logits"
    cache.mkdir()
    params = {"strategy": "bayes", "cache": str(cache)}
    empty = cell_fingerprint("mos4d", "semantickitti", params)
    (cache / "0123abcd").mkdir()
    (cache / "0123abcd" / "000000.npy").write_bytes(b"logits of another cell")
    # Other cells writing to the shared cache, or a clone without it, leave the identity as it was.
    assert cell_fingerprint("mos4d", "semantickitti", params) == empty
    assert cell_fingerprint("mos4d", "semantickitti", {**params, "cache": str(tmp_path / "absent")}) == empty
    assert "folders" not in empty

    pred = tmp_path / "pred"
    pred.mkdir()
    (pred / "000000.label").write_bytes(b"\x00" * 8)
    before = cell_fingerprint("predictions", "semantickitti", {"dir": str(pred)})
    (pred / "000000.label").write_bytes(b"\x01" * 8)  # a rewritten prediction file is new input
    after = cell_fingerprint("predictions", "semantickitti", {"dir": str(pred)})
    assert before["folders"] != after["folders"] and before["sha256"] != after["sha256"]
