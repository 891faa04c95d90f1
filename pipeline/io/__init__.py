"""File and message formats: MCAP reading (with truncated-file recovery) and writing, ROS 2 schemas,
messages and transforms, PointCloud2, the tf tree, RELLIS-3D files. Imports :mod:`pipeline.core` only.
"""
