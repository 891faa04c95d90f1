"""Progress bars for long work, with a quiet mode for CI logs.

Bars go to stderr through tqdm. They are off when ``set_quiet(True)`` was called (``calibpipe -q``), when the
environment variable ``CALIBPIPE_QUIET`` is set to a non-empty value other than ``0``, or when stderr is not
a terminal (tqdm then only prints clutter into log files).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

from tqdm import tqdm

T = TypeVar("T")
_quiet = False


def set_quiet(quiet: bool) -> None:
    global _quiet
    _quiet = quiet


def is_quiet() -> bool:
    env = os.environ.get("CALIBPIPE_QUIET", "")
    return _quiet or (env not in ("", "0")) or not sys.stderr.isatty()


def progress(iterable: Iterable[T], total: int | None = None, desc: str = "") -> Iterator[T]:
    """Iterate with a progress bar (unless quiet)."""
    return iter(tqdm(iterable, total=total, desc=desc, disable=is_quiet(), leave=False, dynamic_ncols=True))


def progress_bar(total: int, desc: str = "", disable: bool = False) -> tqdm:
    """A manually updated bar (``bar.update(n)``, ``bar.set_postfix(loss=...)``); a no-op when quiet or ``disable``."""
    return tqdm(total=total, desc=desc, disable=disable or is_quiet(), leave=False, dynamic_ncols=True)
