"""The network, its losses, the SCL batch composition, training, evaluation, distributed training, curves,
and the model file. Imports :mod:`pipeline.data` and below.
"""
