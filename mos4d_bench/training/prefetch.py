"""Batches prepared one ahead of the training step, in a worker thread, in order.

Reading and augmenting a batch (numpy, which releases the GIL in its kernels) then overlaps the
step's forward and backward pass. Items are prepared in their order by one worker, so a seeded
generator a preparation draws from is consumed exactly as in a plain loop: results do not change.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, TypeVar

T = TypeVar("T")


def prefetch(prepare: Callable[[Any], T], items: Sequence[Any], depth: int = 1) -> Iterator[T]:
    """``prepare(item)`` for every item, in order, computed up to ``depth`` items ahead in a worker thread.

    ``depth`` 0 prepares each item when it is asked for, in the caller's thread. Stopping early
    (``break``, an exception, closing the generator) waits for the item in flight and drops it.
    """
    if depth < 1:
        yield from (prepare(item) for item in items)
        return
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mos4d-loader")
    pending: list[Future] = []
    try:
        nxt = 0
        for _ in range(len(items)):
            while nxt < len(items) and len(pending) <= depth:
                pending.append(pool.submit(prepare, items[nxt]))
                nxt += 1
            yield pending.pop(0).result()
    finally:
        for future in pending:
            future.cancel()
        pool.shutdown(wait=True)
