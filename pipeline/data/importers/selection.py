"""``--frames START:STOP:STEP``: which of a source's frames an import writes.

Positions count the source's frames from 0 in its own order (for KITTI the frame number when the folder starts at
0), as a Python slice does: ``START`` included, ``STOP`` excluded, every ``STEP``-th. Each part may be left out
(``:100``, ``50:``, ``::10``; ``START`` alone, ``7``, is that one frame); they are non-negative integers and
``STEP`` is at least 1. A ``STOP`` beyond the source's end stops at its end; a selection that holds no frame of the
source is an :class:`~pipeline.data.importers.source.ImportUsageError` (exit 2), as is a malformed text.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from pipeline.data.importers.source import ImportUsageError

__all__ = ["FrameSelection", "parse_frames"]

_PART = re.compile(r"^\d+$")


@dataclass(frozen=True)
class FrameSelection:
    """``start``, ``stop`` (None: the source's end) and ``step`` of ``--frames``."""

    start: int = 0
    stop: int | None = None
    step: int = 1

    def __str__(self) -> str:
        return f"{self.start}:{'' if self.stop is None else self.stop}:{self.step}"

    def positions(self, count: int) -> range:
        """The positions selected among ``count`` frames; an :class:`ImportUsageError` when none is."""
        stop = count if self.stop is None else min(self.stop, count)
        selected = range(self.start, stop, self.step)
        if len(selected) == 0:
            raise ImportUsageError(f"--frames {self}: selects no frame of the source's {count} (positions 0 to "
                                   f"{count - 1})" if count else f"--frames {self}: the source has no frames")
        return selected


def parse_frames(text: str) -> FrameSelection:
    """``START:STOP:STEP`` (parts optional, the module docstring) -> :class:`FrameSelection`."""
    parts = text.strip().split(":")
    if len(parts) > 3 or any(part and not _PART.match(part) for part in parts):
        raise ImportUsageError(f"--frames {text!r}: expected START:STOP:STEP, non-negative integers, each optional "
                               "(e.g. 0:100:2, ::10, 50:)")
    if len(parts) == 1:
        if not parts[0]:
            raise ImportUsageError("--frames '': expected START:STOP:STEP (e.g. 0:100:2)")
        start = int(parts[0])
        return FrameSelection(start, start + 1, 1)
    start = int(parts[0]) if parts[0] else 0
    stop = int(parts[1]) if parts[1] else None
    step = int(parts[2]) if len(parts) == 3 and parts[2] else 1
    if step < 1:
        raise ImportUsageError(f"--frames {text!r}: STEP must be at least 1")
    return FrameSelection(start, stop, step)
