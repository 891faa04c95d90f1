"""Read ahead: a source's next frames are read in a thread while the writer compresses the current one.

Reading a frame (``np.fromfile``, a file's bytes) and compressing a chunk (zstd) both release the GIL, so on two
cores they overlap. At most ``depth`` frames wait in the queue, so memory stays bounded whatever the drive's length.
An exception in the reading thread is raised in the caller at the frame where it happened; when the caller stops
early (an error while writing, Ctrl-C) the thread is told to stop and is joined.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator
from typing import TypeVar

__all__ = ["prefetched"]

T = TypeVar("T")
_DONE = object()
_POLL_S = 0.1


def prefetched(items: Iterable[T], depth: int = 2) -> Iterator[T]:
    """The items of ``items`` in order, produced ``depth`` ahead in a daemon thread."""
    if depth < 1:
        raise ValueError(f"depth must be >= 1, got {depth}")
    waiting: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(item: object) -> bool:
        while not stop.is_set():
            try:
                waiting.put(item, timeout=_POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            for item in items:
                if not put((item, None)):
                    return
        except BaseException as exc:  # noqa: BLE001 - handed to the consumer, which raises it
            put((_DONE, exc))
            return
        put((_DONE, None))

    thread = threading.Thread(target=produce, name="calibpipe-import-read", daemon=True)
    thread.start()
    try:
        while True:
            item, error = waiting.get()
            if item is _DONE:
                if error is not None:
                    raise error
                return
            yield item
    finally:
        stop.set()
        thread.join()
