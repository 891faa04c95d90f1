"""An advisory lock on a file (``fcntl.flock``), shared by the stage cache and the batch's output folder.

The lock belongs to the open file: two processes (or two opens in one process) exclude each other, and the kernel
releases it when its holder dies (SIGKILL included), so a killed process never leaves it stuck. The lock file itself
stays where it is (removing it while another process waits on it would give two holders).
"""

from __future__ import annotations

import contextlib
import fcntl
from collections.abc import Callable, Iterator
from pathlib import Path

__all__ = ["exclusive_lock"]


@contextlib.contextmanager
def exclusive_lock(path: Path, on_wait: Callable[[], None] | None = None) -> Iterator[None]:
    """Hold the lock on ``path`` (created, with its folder, when missing) for the block. When another holder has it,
    ``on_wait()`` is called once before waiting for it; an exception raised there gives up instead of waiting."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if on_wait is not None:
                on_wait()
            fcntl.flock(handle, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)
