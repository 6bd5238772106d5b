"""Run a generator one step ahead in a background thread.

Reading a compressed capture is two kinds of work: inflating and scanning bytes (ISA-L and the
numba kernels, which release the GIL) and building columns from them (numpy and Python, which
hold it).  ``prefetch(make)`` runs the generator ``make()`` in a thread and yields its items in
order, at most ``depth`` ahead, so the two run on two cores.  What the generator raises is
raised to the consumer at the same point of the stream, after every item before it (a truncated
file still delivers all its good blocks first).  Closing the consumer stops and closes the
producer; its memory stays bounded by ``depth`` items.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Iterator
from typing import TypeVar

T = TypeVar("T")

_DONE = object()


def prefetch(make: Callable[[], Iterator[T]], depth: int = 2, name: str = "survive-py-prefetch") -> Iterator[T]:
    """The items of ``make()``, produced in a background thread at most ``depth`` ahead."""
    items: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(entry) -> bool:
        while not stop.is_set():
            try:
                items.put(entry, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        gen = None
        try:
            gen = make()
            for item in gen:
                if not put((True, item)):
                    return
            put((True, _DONE))
        except BaseException as exc:  # handed to the consumer, raised there
            put((False, exc))
        finally:
            if gen is not None and hasattr(gen, "close"):
                gen.close()

    worker = threading.Thread(target=produce, name=name, daemon=True)
    worker.start()
    try:
        while True:
            ok, item = items.get()
            if not ok:
                raise item
            if item is _DONE:
                return
            yield item
    finally:
        stop.set()
        while True:  # unblock a producer waiting on a full queue
            try:
                items.get_nowait()
            except queue.Empty:
                break
        worker.join(timeout=5.0)
