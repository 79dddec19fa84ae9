"""The model zoo: one folder per shipped model, a manifest the tree writes, retired models re-makeable, <= 60 MB."""

import subprocess

from mos4d_bench.report import zoo


def test_the_manifest_is_what_the_tree_gives():
    assert zoo.main(["--check"]) == 0, "docs/models.md is stale: python -m mos4d_bench.report.zoo"


def test_every_shipped_model_is_a_folder_with_its_card_and_a_models_file_entry():
    models = zoo.shipped_models()
    assert models
    for m in models:
        assert (m.folder / "model_card.md").is_file() and (m.folder / "model_card.json").is_file(), m.folder
        loose = [p.name for p in m.folder.iterdir() if p.name.startswith(m.name + "_")]
        assert not loose, f"{m.folder}: sibling files belong in the folder under plain names: {loose}"
        assert (m.folder / f"{m.name}.pt").is_file() or (m.folder / "arch_cfg.yaml").is_file(), m.folder
        assert m.entry is not None, f"{m.name}: no [train.*] entry ships it (so nothing says how to re-make it)"
    for folder in set(zoo.WEIGHTS_DIRS.values()):  # nothing but folders (and a README) beside them
        if folder.is_dir():
            assert all(p.is_dir() or p.suffix == ".md" for p in folder.iterdir()), folder


def test_retired_models_are_out_of_the_tree_and_re_makeable():
    entries, retired = zoo.train_entries(), zoo.retired()
    assert retired
    for name, r in retired.items():
        assert not (zoo.REPO / r["path"]).exists(), f"{name} is retired but still at {r['path']}"
        assert r["train"] == "" or r["train"] in entries, name
        held = subprocess.run(["git", "cat-file", "-e", f"{r['commit']}:{r['path']}"], cwd=zoo.REPO)
        assert held.returncode == 0, f"{name}: commit {r['commit']} does not hold {r['path']}"


def test_tracked_weights_fit_the_budget():
    total = sum(m.megabytes for m in zoo.shipped_models())
    assert total <= zoo.LIMIT_MB, f"{total:.1f} MB of weights in the tree (at most {zoo.LIMIT_MB} MB)"
