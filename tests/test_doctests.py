"""Every ``>>>`` example in the package's docstrings runs (CI runs plain ``pytest``, so they are collected here)."""

import doctest
import importlib
import pkgutil
from pathlib import Path

import pytest

import mos4d_bench
import mos4d_bench.baselines
import mos4d_bench.methods


def modules_with_examples() -> list[str]:
    names = []
    roots = [mos4d_bench, mos4d_bench.methods, mos4d_bench.baselines]  # methods/, baselines/ live elsewhere
    infos = [i for root in roots for i in pkgutil.walk_packages(root.__path__, root.__name__ + ".")]
    for info in infos:
        spec = importlib.util.find_spec(info.name)
        if spec and spec.origin and spec.origin.endswith(".py") and ">>>" in Path(spec.origin).read_text():
            names.append(info.name)
    return names


MODULES = modules_with_examples()


def test_examples_are_found_in_every_layer():
    for name in ("mos4d_bench.env", "mos4d_bench.runner", "mos4d_bench.scoring.scorer", "mos4d_bench.method",
                 "mos4d_bench.baselines.range_image.postprocess"):
        assert name in MODULES


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
