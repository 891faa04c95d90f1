"""The ``calibpipe`` command line: click commands only, the one place that imports :mod:`stages`.

:mod:`pipeline.cli.app` holds the group, its options and the error handling of :func:`main`; each other module adds
the commands of one area. Commands import the library inside their bodies, so ``calibpipe --help`` loads no torch.
"""

from pipeline.cli import calibrate, data, demo, inspection, learn  # noqa: F401  (each registers its commands)
from pipeline.cli.app import cli, main

__all__ = ["cli", "main"]
