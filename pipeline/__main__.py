"""``python -m pipeline`` is the ``calibpipe`` command."""

from pipeline.cli import main

main()
