"""The suite schema is checked in one place, when a suite is loaded: defaults filled, unknown keys named."""

from pathlib import Path

import pytest

from mos4d_bench.scoring.bootstrap import Bootstrap
from mos4d_bench.suites.files import expand_cells
from mos4d_bench.suites.schema import SuiteError, load_suite, parse_suite
from mos4d_bench.suites.spec import DEFAULT_COLUMNS, Sweep

SUITES = Path(__file__).resolve().parents[2] / "suites"


def table(**parts):
    base = {"name": "toy", "version": 3, "dataset": {"root": "r", "sequences": ["00"]}, "methods": [{"name": "static"}]}
    return {**base, **parts}


def test_defaults_are_filled_and_the_table_given_back_as_read():
    given = table(evaluation={"max_range": 40.0})
    suite = parse_suite(given, "toy.toml")
    assert (suite.name, suite.version, suite.path, suite.stem, suite.title) == ("toy", 3, "toy.toml", "toy", "toy v3")
    assert (suite.evaluation.min_range, suite.evaluation.max_range) == (0.0, 40.0)
    assert suite.evaluation.to_dict() == {"max_range": 40.0, "min_range": 0.0}  # the table's order, as cells record
    assert list(suite.evaluation.to_dict()) == ["max_range", "min_range"]
    assert (suite.run.seed, suite.run.export_predictions, suite.run.submission_zip) == (0, False, False)
    assert suite.dataset.format == "semantickitti" and suite.dataset.pose_axis == [None]
    report = suite.report
    assert (report.title, report.columns, report.bootstrap, report.order) == ("toy v3", DEFAULT_COLUMNS, Bootstrap(),
                                                                               1000)
    assert given == table(evaluation={"max_range": 40.0})  # the given table is left as it was
    written = suite.to_dict()
    assert list(written) == ["name", "version", "dataset", "methods", "evaluation", "run", "path"]
    assert written["dataset"] == {"root": "r", "sequences": ["00"], "format": "semantickitti"}
    again = parse_suite(written)
    assert again == suite and again.to_dict() == written


def test_a_split_names_its_sequences_and_the_report_its_parts():
    suite = parse_suite(table(dataset={"synthetic": {"preset": "tiny"}, "sequences": "val", "frames": [0, 4]},
                              report={"sweep": {"x": "prior", "series": ["n_scans"]}, "bootstrap": {"block": 5},
                                      "published": False, "leaderboard": True, "claims": ["x"]}))
    assert suite.dataset.sequences == ["08"] and suite.dataset.split == "val"
    assert suite.dataset.frames_of("08") == [0, 4]
    report = suite.report
    assert report.sweep == Sweep(x="prior", series=["n_scans"], xlabel="prior")
    assert report.sweep.keys == ["prior", "n_scans"]
    assert report.bootstrap == Bootstrap(block=5) and report.published is None
    assert report.leaderboard and report.claims == ["x"] and report.compare is None and report.paired is None


@pytest.mark.parametrize(("parts", "message"), [
    ({"evaluation": {"max_rnage": 1.0}}, "unknown [evaluation] keys ['max_rnage']"),
    ({"run": {"sed": 1}}, "unknown [run] keys ['sed']"),
    ({"report": {"colums": []}}, "unknown [report] keys ['colums']"),
    ({"report": {"sweep": {"x": "p", "z": 1}}}, "unknown [report] sweep keys ['z']"),
    ({"report": {"bootstrap": {"blocks": 5}}}, "unknown [report] bootstrap keys ['blocks']"),
    ({"report": {"paired": {"axis": "poses"}}}, "[report] needs 'reference'"),
    ({"report": {"published": 3}}, "published must name a published table or be false"),
    ({"dataset": ["00"]}, "[dataset] must be a table"),
    ({"methods": [{"name": "static", "grid": {"p": []}}]}, "grid `p` must be a non-empty list"),
])
def test_bad_keys_are_named_when_the_suite_is_parsed(parts, message):
    with pytest.raises(SuiteError) as caught:
        parse_suite(table(**parts), "bad.toml")
    assert str(caught.value).startswith("bad.toml: ") and message in str(caught.value)


def test_every_repository_suite_parses_back_from_its_table():
    for path in sorted(SUITES.glob("*.toml")):
        suite = load_suite(path)
        assert suite.path == str(path.resolve()) and suite.stem == path.stem
        assert parse_suite(suite.to_dict()) == suite, path.name


def test_a_cells_config_keeps_its_keys_in_their_order(tmp_path):
    """What a cell records and resume compares: the keys cells have always had, optional ones only when set."""
    suite = parse_suite(table(dataset={"root": str(tmp_path), "sequences": ["00"], "poses": ["file", "kiss-icp"]},
                              run={"export_predictions": True, "submission_zip": True},
                              methods=[{"name": "random", "role": "baseline", "grid": {"p": [0.1]}}]))
    cells = expand_cells(suite, tmp_path / "out", resolve=False)
    assert [c.id for c in cells] == ["random_p=0.1_poses=file", "random_p=0.1_poses=kiss-icp"]
    config = cells[1].to_dict()
    assert list(config) == ["id", "dir", "method", "params", "dataset", "evaluation", "seed", "export_predictions",
                            "suite", "role", "submission_zip", "fingerprint"]
    assert list(config["dataset"]) == ["format", "sequences", "frames", "root", "options", "poses"]
    assert config["dataset"]["poses"] == "kiss-icp" and config["suite"] == {"name": "toy", "version": 3}
    assert config["dir"] == str((tmp_path / "out").resolve() / "random_p=0.1_poses=kiss-icp")
    plain = expand_cells(parse_suite(table(dataset={"root": str(tmp_path), "sequences": ["00"]})), tmp_path)[0]
    assert list(plain.to_dict()) == ["id", "dir", "method", "params", "dataset", "evaluation", "seed",
                                     "export_predictions", "suite", "fingerprint"]
    assert "poses" not in plain.to_dict()["dataset"] and plain.to_dict()["dataset"]["frames"] is None
