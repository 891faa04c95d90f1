"""A drive's calibration: reading the user's inputs, pairing, selection, the chain, the edge score, the
gate, the report, overlays, batches, and scoring against a known truth. Imports :mod:`pipeline.learn` and below.
"""
