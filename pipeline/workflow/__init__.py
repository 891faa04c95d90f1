"""The stage cache, the runner, experiments and regression checks. Imports every library layer below it;
only :mod:`stages` and :mod:`pipeline.cli` sit above.
"""
