"""The ``mos4d-bench`` command: each command group lives in its own module and registers on ``app``."""

from mos4d_bench.cli import (  # noqa: F401 (each module registers its commands)
    compare,
    convert,
    data,
    demo,
    describe,
    leaderboard,
    maps,
    realism,
    run,
    score,
    simulate,
    suite,
    train,
)
from mos4d_bench.cli.app import app


def main() -> None:
    app()

