"""Synthetic off-road world for calibpipe: a procedural scene, a vectorised ray caster and two sensors.

- :mod:`pipeline.synth.scene` -- the world (terrain with relief, trees, bushes, poles, boxes, walls, people,
  rocks; textures, sun and sky) generated from a seeded ``numpy.random.Generator`` around a driven path.
- :mod:`pipeline.synth.raycast` -- ``cast_rays``: closest hit of many rays against the terrain and the objects,
  with the textured albedo at each hit.
- :mod:`pipeline.synth.sensors` -- the camera (rendered through given pixel rays) and the spinning LiDARs
  (Ouster OS1-64 and Velodyne VLP-32C, in RELLIS-3D's ``.bin`` conventions).

World frame: x east, y north, z up, metres. Transforms follow :mod:`pipeline.core.geometry` (``p_a = T_a_b @ p_b``).
"""
