"""User-facing error types.

Every error a user can cause (a bad config, a missing or malformed input file, a stage that cannot run)
is raised as a subclass of :class:`CalibpipeError`. The CLI prints it as one line ``error: <message>`` and
exits with :attr:`CalibpipeError.exit_code` (2 for usage and configuration errors, 1 for runtime failures);
a traceback is shown only with ``-v``. Messages name the file, topic or config key and what was expected.
"""

from __future__ import annotations


class CalibpipeError(Exception):
    """Base class of errors caused by user input rather than by a bug."""

    exit_code = 1


class ConfigError(CalibpipeError):
    """A configuration file, key or ``--set`` override is invalid (``<key.path>: expected ..., got ...``)."""

    exit_code = 2


class InputError(CalibpipeError):
    """An input file (dataset file, drive, model) is missing, unreadable or malformed."""


class StageError(CalibpipeError):
    """A pipeline stage cannot run (e.g. its upstream output is missing)."""


class CacheCorruptError(InputError):
    """A cached output was damaged after it was written: a chunk of a Zarr store fails its checksum or does not
    decode. The message names the chunk file, what was read from it and the stage to rerun with ``--force``."""


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message for a one-line error (its type's name when the message is empty)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__
