"""Source datasets on disk (RELLIS-3D, KITTI odometry), read into one frame index for ingest.

- :mod:`pipeline.datasets.frames` -- the index: sequences with their calibration, frames with their files.
- :mod:`pipeline.datasets.rellis3d` -- the RELLIS-3D layout users download (either LiDAR).
- :mod:`pipeline.datasets.kitti_odometry` -- KITTI odometry, the dataset LCCNet was built on.
"""
