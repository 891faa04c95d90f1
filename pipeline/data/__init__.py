"""Datasets on disk, the frame store, ingest and precompute, and the precomputed network inputs.
Imports :mod:`pipeline.core`, :mod:`pipeline.io` and :mod:`pipeline.config`.
"""
