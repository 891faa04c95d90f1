"""The lowest layer: geometry, camera models, depth images, SE(3) statistics, beam tables, and the small
utilities every layer uses (progress bars, atomic files, overlays). Imports nothing else of ``pipeline``
but :mod:`pipeline.errors`.
"""
