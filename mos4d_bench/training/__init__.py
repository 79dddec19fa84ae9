"""Training utilities shared by the learned methods.

Sessions on the training machines end at any time, so a run is a sequence of sittings:
every trainer saves ``last.pt`` (model, optimiser, epoch, step, RNG states, elapsed time and
its history of sittings) often and atomically, resumes from it with ``--resume``, keeps
``best.pt`` (the weights of the best validation IoU, with the same history), logs
``curves.csv``/``curves.png`` and writes its model card from what it recorded.

Adding a trainer: a function ``train(config: TrainConfig) -> dict`` (the model card) next
to the method, named by the method class's ``trainer = "module:function"`` attribute. It builds
its data, model and optimiser, opens a :class:`~mos4d_bench.training.sittings.Run`, and hands the
shared loop a ``Plan`` and its ``Hooks`` (prepare a batch, step, validate, the best weights).

- :mod:`~mos4d_bench.training.config`: :class:`TrainConfig` and the trainer lookup.
- :mod:`~mos4d_bench.training.checkpoints`: ``last.pt`` / ``best.pt``, written atomically, read as data.
- :mod:`~mos4d_bench.training.curves`: ``curves.csv`` and ``curves.png``.
- :mod:`~mos4d_bench.training.card`: the history of sittings and the model card made from it.
- :mod:`~mos4d_bench.training.sittings`: the one epoch loop of every trainer (4DMOS, MapMOS, lmnet,
  semantic SalsaNext): order, batches, ``budget_s`` stops, schedule, validation, best and last, curves,
  plateau (imported by them, not here); :mod:`~mos4d_bench.training.prefetch`: batches prepared ahead.
"""

from mos4d_bench.training.card import History, hardware, write_model_card
from mos4d_bench.training.checkpoints import Checkpointer, atomic_save, load_resume_state
from mos4d_bench.training.config import TrainConfig, trainer, trainers
from mos4d_bench.training.curves import CurveLog

__all__ = ["Checkpointer", "CurveLog", "History", "TrainConfig", "atomic_save", "hardware", "load_resume_state",
           "trainer", "trainers", "write_model_card"]
