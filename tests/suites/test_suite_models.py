"""[train.NAME] sections, {train.NAME} weights, --train-missing, optional_params, per-sequence frames."""

import inspect
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from mos4d_bench.cli import app
from mos4d_bench.cli.common import sequence_ids
from mos4d_bench.datasets.synthetic import PRESETS
from mos4d_bench.method import METHODS, Method, make_method, method_class
from mos4d_bench.suites import SuiteError, expand_cells, load_suite, run_suite
from mos4d_bench.suites.models import model_status, train_missing
from mos4d_bench.testing import write_toy_sequence
from mos4d_bench.types import StepOutput

REPO = Path(__file__).resolve().parents[2]

SUITE = """
name = "needs-a-model"
version = 1
[dataset]
root = "{root}"
sequences = ["00", "01"]
frames = {{ "00" = [0, 3], "01" = [1, 4] }}
[train.toy]
method = "toy"
data = "{root}"
train = ["00"]
val = ["01"]
out = "{runs}/toy"
params = {{ level = 0.7 }}
shipped = "{shipped}"
[[methods]]
name = "weighted"
params = {{ weights = "{{train.toy}}", note = "{{out}}/cache" }}
optional_params = {{ unknown_option = 1, level = 0.9 }}
[[methods]]
name = "static"
optional_params = {{ cache = "x" }}
"""


class Weighted(Method):
    """Reads its 'weights' file (a float) and labels points moving when their x exceeds it."""

    name = "weighted"

    def __init__(self, weights: str, note: str = "", level: float = 0.5) -> None:
        self.threshold = float(Path(weights).read_text())
        self.level = level

    def params(self):
        return {"threshold": self.threshold, "level": self.level}

    def step(self, obs):
        return StepOutput((np.asarray(obs["points"])[:, 0] > self.threshold).astype(np.float32))


CALLS: list[str] = []


def toy_train(config):
    """The toy method's trainer, found through its class's `trainer` attribute (the public route)."""
    CALLS.append(config.command())
    config.out.mkdir(parents=True, exist_ok=True)
    (config.out / "best.pt").write_text(str(config.params["level"]))
    (config.out / "best.json").write_text(json.dumps({"finished": True}))
    return {"finished": True}


class Toy(Method):
    name = "toy"
    trainer = f"{__name__}:toy_train"

    def step(self, obs):
        return StepOutput(np.zeros(len(obs["points"]), np.float32))


@pytest.fixture
def setup(tmp_path, monkeypatch):
    root = tmp_path / "data"
    write_toy_sequence(root, "00", n_scans=4, n_points=200)
    write_toy_sequence(root, "01", n_scans=5, n_points=200, seed=3)
    monkeypatch.setitem(METHODS, "weighted", f"{__name__}:Weighted")
    monkeypatch.setitem(METHODS, "toy", f"{__name__}:Toy")
    CALLS.clear()
    calls = CALLS
    path = tmp_path / "suite.toml"
    path.write_text(SUITE.format(root=root, runs=tmp_path / "runs", shipped=tmp_path / "shipped.pt"))
    return path, tmp_path, calls


def test_weights_lookup_order(setup):
    path, tmp, _ = setup
    toy = load_suite(path).train["toy"]
    out = tmp / "runs" / "toy"
    assert model_status(toy).source == "missing" and model_status(toy).weights == out / "best.pt"
    out.mkdir(parents=True)
    (out / "best.pt").write_text("0.1")
    assert model_status(toy).source == "partial"  # no model card saying finished
    (tmp / "shipped.pt").write_text("0.2")
    assert model_status(toy).source == "shipped"  # shipped beats an unfinished run
    (out / "best.json").write_text('{"finished": true}')
    assert model_status(toy).source == "trained"


def test_a_run_that_was_shipped_resolves_to_the_shipped_weights(setup):
    """After `ship`, the run folder left behind must not give this checkout other weights than a clone's."""
    from mos4d_bench.provenance import file_sha256
    from mos4d_bench.training.ship import ship

    path, tmp, _ = setup
    toy = load_suite(path).train["toy"]
    out = tmp / "runs" / "toy"
    out.mkdir(parents=True)
    (out / "best.pt").write_text("0.1")
    (out / "best.json").write_text('{"finished": true}')
    ship(out, tmp / "shipped.pt")  # the card beside it records best.pt's sha256
    status = model_status(toy)
    assert (status.source, status.weights) == ("shipped", tmp / "shipped.pt")
    assert json.loads((tmp / "shipped.json").read_text())["shipped"]["source_sha256"] == file_sha256(out / "best.pt")
    (out / "best.pt").write_text("0.3")  # trained on after shipping: the new run wins again
    assert model_status(toy).source == "trained"
    (tmp / "shipped.json").write_text("not json")  # an unreadable card is no match either
    assert model_status(toy).source == "trained"


def test_cells_record_models_params_and_frames(setup):
    path, tmp, _ = setup
    suite = load_suite(path)
    (tmp / "shipped.pt").write_text("0.2")
    weighted, static = expand_cells(suite, tmp / "out")
    assert weighted.params == {"weights": str(tmp / "shipped.pt"), "note": str((tmp / "out").resolve() / "cache"),
                               "level": 0.9}  # the unknown optional parameter is not passed
    assert weighted.models["toy"]["source"] == "shipped" and len(weighted.models["toy"]["sha256"]) == 64
    assert "mos4d-bench train toy" in weighted.models["toy"]["command"]
    assert static.params == {} and "models" not in static.to_dict()  # cells without models keep their old configs
    assert weighted.dataset.frames == {"00": [0, 3], "01": [1, 4]}


def test_missing_weights_fail_the_cell_with_the_command_then_train_missing_makes_them(setup):
    path, tmp, calls = setup
    board = run_suite(path, tmp / "out")
    status = dict(zip(board["cell"], board["status"]))
    assert status == {"weighted": "needs training", "static": "ok"}
    error = json.loads((tmp / "out" / "weighted" / "error.json").read_text())["error"]
    assert "FileNotFoundError" in error and "mos4d-bench train toy" in error and "--train-missing" in error
    board = run_suite(path, tmp / "out", train_missing=True)
    assert len(calls) == 1 and "--param level=0.7" in calls[0]
    assert set(board["status"]) == {"ok"}
    summary = json.loads((tmp / "out" / "weighted" / "summary.json").read_text())
    assert summary["method"]["params"]["threshold"] == 0.7 and summary["cell"]["models"]["toy"]["source"] == "trained"
    per_seq = [json.loads((tmp / "out" / "weighted" / f"seq_{s}" / "summary.json").read_text()) for s in ("00", "01")]
    assert [s["dataset"]["frames"] for s in per_seq] == [[0, 3], [1, 4]] and summary["n_scans"] == 6
    assert train_missing(load_suite(path)) and len(calls) == 1  # nothing missing: no training


def test_moved_output_folder_still_resumes_with_out_paths(setup, monkeypatch):
    path, tmp, _ = setup
    (tmp / "shipped.pt").write_text("0.2")
    run_suite(path, tmp / "out")
    (tmp / "out").rename(tmp / "moved")
    from mos4d_bench.suites import cells

    ran = []
    real = cells.run_cell
    monkeypatch.setattr(cells, "run_cell", lambda cell, **kw: ran.append(cell.id) or real(cell, **kw))
    run_suite(path, tmp / "moved")
    assert ran == []


def test_tables_spell_out_paths_as_the_suite_does_wherever_it_ran(setup):
    """A parameter made from `{out}` reads the same in a table whichever folder the suite ran in (a
    revalidation builds its tables in a scratch folder); other paths are left as they are."""
    path, tmp, _ = setup
    (tmp / "shipped.pt").write_text("0.2")
    shown = []
    for out in (tmp / "out", tmp / "elsewhere" / "scratch"):
        board = run_suite(path, out)
        shown.append(json.loads(dict(zip(board["cell"], board["params"]))["weighted"]))
    assert shown[0] == shown[1]
    assert shown[0]["note"] == "{out}/cache" and shown[0]["weights"] == str(tmp / "shipped.pt")


def test_bad_train_sections_are_suite_errors(tmp_path):
    base = '''name = "x"\nversion = 1\n[dataset]\nroot = "r"\nsequences = ["00"]\n'''
    cases = {
        '[train.a]\nmethod = "mos4d"\n[[methods]]\nname = "static"\n': "needs",
        '[train.a]\nmethod = "m"\ndata = "d"\ntrain = []\nval = []\nout = "o"\ncolour = 1\n'
        '[[methods]]\nname = "static"\n': "unknown keys",
        '[[methods]]\nname = "mos4d"\nparams = { weights = "{train.nope}" }\n': "no [train.nope] section",
        'frames = { "09" = [0, 2] }\n[[methods]]\nname = "static"\n': "not in `sequences`",
    }
    for i, (text, message) in enumerate(cases.items()):
        file = tmp_path / f"s{i}.toml"
        file.write_text(base + text)  # (the last case's frames continue the [dataset] table)
        with pytest.raises(SuiteError, match=message.replace("[", r"\[").replace("`", ".")):
            load_suite(file)


def test_every_repository_suite_loads_and_expands(tmp_path):
    root = write_toy_sequence(tmp_path / "toy", "08", n_scans=2, n_points=50)
    counts = {}
    for path in sorted((REPO / "suites").glob("*.toml")):
        suite = load_suite(path)
        counts[path.stem] = expand_cells(suite, tmp_path / path.stem, data=root)
        for cell in counts[path.stem]:
            # Methods read their settings from the weights when built: where those exist, the cell's
            # parameters must agree with them; where they are not trained yet, every name must exist.
            weights = cell.params.get("weights")
            if weights and not Path(weights).exists():
                assert set(cell.params) <= set(inspect.signature(method_class(cell.method)).parameters)
            else:
                make_method(cell.method, **cell.params)
    sweep = counts["receding-prior-sweep-v2"]
    assert len(sweep) == 40 and {c.params["prior"] for c in sweep} == {0.01, 0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 0.99}
    # the window (N, dt) comes from each model's weights; the cells are labelled with it
    assert {c.id.split("_prior=")[0] for c in sweep} == {"N2-dt0.1", "N5-dt0.1", "N10-dt0.1", "N5-dt0.2", "N5-dt0.3"}
    assert all(c.params["cache"].endswith("mos4d-logits") for c in sweep)
    ablation = {c.id: c.params for c in counts["ablation-v2"]}
    assert set(ablation) == {"online", "window", "latest", "bayes", "bayes-p0.25", "D-no-poses", "D-no-poses-test-only",
                             "E-single-output"}
    assert ablation["D-no-poses"]["poses"] is False and ablation["E-single-output"]["strategy"] == "online"
    # [D] and [E] are their own models, trained by the suite's [train] sections
    suite = load_suite(REPO / "suites" / "ablation-v2.toml")
    assert suite.train["mos4d-urban-noposes"].params["poses"] is False
    assert suite.train["mos4d-urban-single"].params["loss_scans"] == "current"
    test_cells = counts["semantickitti-test-v1"]
    assert all(c.export_predictions and c.submission_zip for c in test_cells)
    apollo = counts["apollo-v1"][0].dataset
    assert apollo.format == "apollo" and apollo.frames == {"02": [22300, 24301], "03": [3100, 3601]}
    shift = load_suite(REPO / "suites" / "sensor-shift-v2.toml")
    assert shift.dataset.synthetic == {"domain": "urban", "sensor": "vlp16", "preset": "default"}
    assert [c.id for c in counts["sensor-shift-v2"]] == [c.id for c in counts["synthetic-benchmark-v2"]]
    # Table I at benchmark size: Table I's very cells on 48 sequences, simulated by the command its comment gives
    large, table1 = counts["synthetic-benchmark-large-v1"], counts["synthetic-benchmark-v2"]
    assert [(c.id, c.params) for c in large] == [(c.id, c.params) for c in table1]
    assert large[0].sequences == [f"{i:02d}" for i in range(11, 59)]
    text = (REPO / "suites" / "synthetic-benchmark-large-v1.toml").read_text()
    command = next(line for line in text.splitlines() if "mos4d-bench simulate" in line).split()
    option = dict(zip(command, command[1:]))
    assert sequence_ids(option["--sequences"]) == large[0].sequences
    assert int(option["--scans"]) == PRESETS["default"]["test_scans"] and option["--seed"] == "0"
    assert option["--azimuth"] == "0" and PRESETS["default"]["azimuth"] is None  # both: the sensor's native count
    assert command[command.index("simulate") + 1] == load_suite(
        REPO / "suites" / "synthetic-benchmark-large-v1.toml").dataset.root
    # Table I now: v1's very cells grown to 72 sequences, its data the same command over 11-82
    grown = counts["synthetic-benchmark-large-v2"]
    assert [(c.id, c.params) for c in grown] == [(c.id, c.params) for c in large]
    assert grown[0].sequences == [f"{i:02d}" for i in range(11, 83)] and grown[0].dataset.root == large[0].dataset.root
    text = (REPO / "suites" / "synthetic-benchmark-large-v2.toml").read_text()
    command = next(line for line in text.splitlines() if "mos4d-bench simulate" in line).split()
    assert sequence_ids(dict(zip(command, command[1:]))["--sequences"]) == grown[0].sequences
    reports = {name: load_suite(REPO / "suites" / f"{name}.toml").report
               for name in ("synthetic-benchmark-large-v1", "synthetic-benchmark-large-v2")}
    on_board = {name: report.leaderboard for name, report in reports.items()}
    assert on_board == {"synthetic-benchmark-large-v1": False, "synthetic-benchmark-large-v2": True}


def test_cli_train_missing_and_bad_backends(setup):
    path, tmp, calls = setup
    runner = CliRunner()
    res = runner.invoke(app, ["suite", str(path), "--out", str(tmp / "cli")])
    assert res.exit_code == 0 and "--train-missing" in res.output and "mos4d-bench train toy" in res.output
    res = runner.invoke(app, ["suite", str(path), "--out", str(tmp / "cli"), "--train-missing"])
    assert res.exit_code == 0, res.output
    assert len(calls) == 1 and "failed" not in res.output
    res = runner.invoke(app, ["suite", str(path), "--out", str(tmp / "cli"), "--backend", "nope"])
    assert res.exit_code == 2 and "unknown backend 'nope'" in res.output
    res = runner.invoke(app, ["suite", str(path), "--out", str(tmp / "cli"), "--address", "x:1"])
    assert res.exit_code == 2 and "for --backend ray" in res.output
    res = runner.invoke(app, ["suite", str(path), "--out", str(tmp / "cli"), "--data", str(tmp / "nowhere")])
    assert res.exit_code == 2 and f"{tmp / 'nowhere'}: no such dataset folder" in res.output.replace("\n", "")


def test_cli_cells_runs_a_part_of_a_suite_and_trains_only_its_models(setup):
    path, tmp, calls = setup
    runner = CliRunner()
    out = tmp / "parts"
    res = runner.invoke(app, ["suite", str(path), "--out", str(out), "--cells", "stat*", "--train-missing"])
    assert res.exit_code == 0, res.output
    assert calls == [] and (out / "static" / "summary.json").is_file()  # static needs no model: nothing trained
    assert not (out / "weighted").exists()  # the other cell is left alone, not run and not failed
    res = runner.invoke(app, ["suite", str(path), "--out", str(out), "--cells", "weighted", "--train-missing"])
    assert res.exit_code == 0, res.output
    assert len(calls) == 1 and (out / "weighted" / "summary.json").is_file()
    board = run_suite(path, out)  # both parts make the whole suite: nothing left to run
    assert set(board["status"]) == {"ok"} and len(calls) == 1
    res = runner.invoke(app, ["suite", str(path), "--out", str(out), "--cells", "mos4d*"])
    said = " ".join(res.output.split())
    assert res.exit_code == 2 and "--cells 'mos4d*' matches no cell (cells: weighted, static)" in said


def test_ray_backend_without_ray_says_how_to_install(setup, monkeypatch):
    import importlib.util

    path, tmp, _ = setup
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "ray" else real(name, *a))
    res = CliRunner().invoke(app, ["suite", str(path), "--out", str(tmp / "r"), "--backend", "ray"])
    assert res.exit_code == 2 and 'pip install "mos4d-bench[ray]"' in res.output
