"""Reading one frame of a logged drive (``dataset.kind: mcap``, :class:`~pipeline.data.frames.McapFrame`) for ingest.

Scans are returned with intensity 0 (a drive's PointCloud2 intensities are not read) and ring -1; the image as PNG
bytes of the decoded frame (lossless). A worker keeps the last few drives it read open, with the log times of their
topics, so each frame is read from the chunks that hold it: frames come in drive order.
"""

from __future__ import annotations

from collections import OrderedDict

import cv2
import numpy as np

from pipeline.data.frames import FrameRef
from pipeline.errors import InputError
from pipeline.io.mcap_reader import DriveReader

__all__ = ["read_mcap_frame"]

KEEP_OPEN = 4  # drives a worker keeps open
_open_drives: OrderedDict[str, DriveReader] = OrderedDict()


def _reader(path: str) -> DriveReader:
    """The open reader of the drive at ``path``; the least recently used one beyond :data:`KEEP_OPEN` is closed."""
    reader = _open_drives.pop(path, None) or DriveReader(path)
    _open_drives[path] = reader
    while len(_open_drives) > KEEP_OPEN:
        _open_drives.popitem(last=False)[1].close()
    return reader


def read_mcap_frame(frame: FrameRef) -> tuple[np.ndarray, tuple[int, int], np.ndarray, np.ndarray]:
    """``(the image as PNG bytes, (width, height), points (N, 4) float32 x y z 0, ring (N,) int16 of -1)`` of an
    MCAP frame."""
    reader, ref = _reader(str(frame.scan_path)), frame.mcap
    for topic in (ref.lidar_topic, ref.image_topic):
        reader.log_times(topic)  # read once per drive: then each frame is read from the chunks that hold it
    cloud = next(reader.clouds(ref.lidar_topic, [ref.scan]))
    image = next(reader.images(ref.image_topic, [ref.image]))
    if image is None:
        raise InputError(f"{frame.image_path}: image {ref.image} on {ref.image_topic} does not decode")
    _, png = cv2.imencode(".png", image.bgr)
    points = np.zeros((len(cloud.xyz), 4), dtype=np.float32)
    points[:, :3] = cloud.xyz
    height, width = image.bgr.shape[:2]
    return png.reshape(-1), (width, height), points, np.full(len(points), -1, dtype=np.int16)
