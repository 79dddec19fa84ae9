"""The leaderboard's index names each suite's best non-oracle cell by the score its table ranks by."""

import pandas as pd

from mos4d_bench.report.leaderboard import write_index


def test_a_map_cleaner_is_best_by_aa_and_a_mos_method_by_iou(tmp_path):
    mos = pd.DataFrame({"cell": ["a", "b", "oracle"], "status": "ok", "oracle": [False, False, True],
                        "iou_final": [0.4, 0.6, 1.0]})
    maps = mos.assign(AA=[97.5, 90.0, 100.0])  # b has the higher IoU, a the better maps
    entries = [{"name": "t1", "paper": "Table I", "board": mos, "stem": "t1-v1"},
               {"name": "clean", "paper": "", "board": maps, "stem": "clean-v1"}]
    text = write_index(entries, tmp_path).read_text()
    assert "| t1 | Table I | 3/3 | b | final IoU_MOS 0.6000 | [t1-v1.md](t1-v1.md) |" in text
    assert "| clean |  | 3/3 | a | AA 97.5000 | [clean-v1.md](clean-v1.md) |" in text
