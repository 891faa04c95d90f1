"""``calibpipe import FORMAT SOURCE --out drive.mcap``: other recordings as ROS 2 MCAP drives that ``calibrate`` reads
with no topic options.

A format is one module here giving an :class:`~pipeline.data.importers.source.ImportSource` (its calibration and an
iterator of frames, :mod:`pipeline.data.importers.source`); :func:`~pipeline.data.importers.drive_output.write_drive`
streams any source into the drive (topics, frames, ``/tf_static``, the temporary name and the rename). Formats:
:mod:`pipeline.data.importers.kitti` (``kitti-raw``, ``kitti-odometry``).
"""
