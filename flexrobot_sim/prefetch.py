"""Run an iterator in a background thread, a few items ahead of its consumer.

sim_node uses it to compute the next simulation chunk while it encodes and publishes the
current one: the simulation's numba kernels release the GIL (nogil=True), so the two run on two
cores. Items arrive in order; an exception raised by the iterator is raised in the consumer at
the point where the failed item would have come.
"""

import queue
import threading
from collections.abc import Iterable, Iterator

_END = object()


def prefetch(items: Iterable, depth: int = 2) -> Iterator:
    """Yield the items of `items`, computed by a daemon thread at most `depth` items ahead.
    Closing the generator (or leaving the consumer's loop) stops the thread after the item it
    is working on."""
    if depth < 1:
        raise ValueError(f"prefetch depth must be >= 1, got {depth}")
    ready: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(entry) -> bool:
        while not stop.is_set():
            try:
                ready.put(entry, timeout=0.05)     # wake up now and then to notice a stop
                return True
            except queue.Full:
                continue
        return False

    def work() -> None:
        try:
            for item in items:
                if not put((item, None)):
                    return
            put((_END, None))
        except BaseException as exc:               # noqa: BLE001 - handed to the consumer
            put((_END, exc))

    worker = threading.Thread(target=work, name="prefetch", daemon=True)
    worker.start()
    try:
        while True:
            item, exc = ready.get()
            if item is _END:
                if exc is not None:
                    raise exc
                return
            yield item
    finally:
        stop.set()
        worker.join()
