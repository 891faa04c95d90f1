"""Beam tables of the spinning LiDARs calibpipe knows: elevation angles in degrees, top beam first (ring 0).

Elevation is measured in the sensor's own frame (z up): ``atan2(z, hypot(x, y))``.
"""

from __future__ import annotations

import numpy as np

# Ouster OS1-64 (gen 1, as in RELLIS-3D): 64 beams spread uniformly from +17.0 deg (ring 0) to -16.4 deg
# (ring 63), the per-ring median elevations of the real RELLIS-3D example scan 000104.bin.
OS1_64_ELEVATIONS_DEG: tuple[float, ...] = tuple(float(a) for a in np.round(np.linspace(17.0, -16.4, 64), 4))

# Velodyne VLP-32C ("Ultra Puck"): the datasheet's 32 non-uniform elevations, -25 .. +15 deg, densest (0.33 deg)
# around the horizon; matches the histogram of the real RELLIS-3D vel000104.bin.
VLP32C_ELEVATIONS_DEG: tuple[float, ...] = (
    15.0, 10.333, 7.0, 4.667, 3.333, 2.333, 1.667, 1.333, 1.0, 0.667, 0.333, 0.0, -0.333, -0.667, -1.0, -1.333,
    -1.667, -2.0, -2.333, -2.667, -3.0, -3.333, -3.667, -4.0, -4.667, -5.333, -6.148, -7.254, -8.843, -11.31,
    -15.639, -25.0,
)
