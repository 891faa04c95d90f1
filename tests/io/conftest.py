"""Module-scoped drives of the ROS 2 and Foxglove profiles (tests/io/mcap_drives.py)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage as FoxgloveCompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap_protobuf.writer import Writer as ProtobufWriter

from pipeline.core.geometry import matrix_to_quaternion_xyzw
from pipeline.io.mcap_writer import DriveWriter
from pipeline.io.pointcloud2 import LAYOUTS
from tests.io.mcap_drives import CLOUD_TOPICS, FOXGLOVE_TYPES, LATENCY, T0, D, H, K, W, foxglove_cloud, random_image
from tests.io.test_mcap_writer import random_points, random_rigid


@pytest.fixture(scope="module")
def ros2(tmp_path_factory):
    """A ROS 2 drive: TF, 3 camera frames (info + jpeg + png + bgr8 + rgb8 + mono8), 3 clouds in each of 4 driver
    layouts (the second Velodyne one with NaN and inf), one empty cloud."""
    rng = np.random.default_rng(7)
    truth = {
        "T": {"velodyne": random_rigid(rng), "camera_optical": random_rigid(rng)},
        "images": [random_image(rng) for _ in range(3)],
        "cam_stamps": [T0 + i * 33_333_333 for i in range(3)],
        "cloud_stamps": [T0 + 5 + i * 100_000_000 for i in range(3)],
        "clouds": {
            topic: [random_points(rng, dtype, 512) for _ in range(3)] for topic, (dtype, _) in CLOUD_TOPICS.items()
        },
    }
    velo = truth["clouds"]["/velodyne_points"][1]
    velo["x"][::7] = np.nan
    velo["z"][3::11] = np.inf
    velo["y"][5::13] = -np.inf
    path = tmp_path_factory.mktemp("ros2") / "drive.mcap"
    with DriveWriter(path, chunk_size=32 * 1024) as w:
        w.write_tf_static([("base_link", c, T) for c, T in truth["T"].items()], stamp_ns=T0 - 1, log_time_ns=T0)
        for img, s in zip(truth["images"], truth["cam_stamps"]):
            w.write_camera_info("/camera/camera_info", s, s + LATENCY, "camera_optical", W, H, K, D)
            w.write_compressed_image("/camera/image_raw/compressed", s, s + LATENCY, "camera_optical", img)
            w.write_compressed_image("/camera/png/compressed", s, s + LATENCY, "camera_optical", img, format="png")
            w.write_image("/camera/image_raw", s, s + LATENCY, "camera_optical", img)
            w.write_image("/camera/rgb", s, s + LATENCY, "camera_optical", img[..., ::-1], encoding="rgb8")
            w.write_image("/camera/mono", s, s + LATENCY, "camera_optical", img[..., 1], encoding="mono8")
        for i, s in enumerate(truth["cloud_stamps"]):
            for topic, (_, height) in CLOUD_TOPICS.items():
                w.write_cloud(topic, s, s + LATENCY, "lidar", truth["clouds"][topic][i], height=height)
        w.write_cloud("/empty/points", T0, T0 + LATENCY, "lidar", np.zeros(0, LAYOUTS["velodyne"]))
    return path, truth


@pytest.fixture(scope="module")
def foxglove(tmp_path_factory):
    rng = np.random.default_rng(5)
    truth = {"image": random_image(rng), "T": [random_rigid(rng) for _ in range(3)], "xyz": {}}
    path = tmp_path_factory.mktemp("foxglove") / "drive.mcap"
    with open(path, "wb") as f, ProtobufWriter(f, chunk_size=16 * 1024) as w:
        for numeric_type, code in FOXGLOVE_TYPES.items():
            info = np.iinfo(code) if np.dtype(code).kind in "iu" else None
            lo, hi = (info.min, info.max) if info else (-50.0, 50.0)
            xyz = rng.uniform(lo, hi, (40, 3)).astype(code)
            if info is None:
                xyz[3] = np.nan
            truth["xyz"][numeric_type] = xyz
            for i in range(2):
                s = T0 + i * 100_000_000
                w.write_message(f"/points/type{numeric_type}", foxglove_cloud(xyz, numeric_type, s),
                                log_time=s + LATENCY, publish_time=s + LATENCY)
        posed = foxglove_cloud(truth["xyz"][7], 7, T0, extra_u8=False)
        posed.pose.position.x, posed.pose.position.z = 1.5, -2.0
        posed.pose.orientation.w = 1.0
        w.write_message("/points/posed", posed, log_time=T0, publish_time=T0)
        empty = PointCloud(frame_id="lidar", point_stride=12)
        w.write_message("/points/empty", empty, log_time=T0, publish_time=T0)

        for i, fmt in enumerate(["png", "jpeg"]):
            ext = ".png" if fmt == "png" else ".jpg"
            image = FoxgloveCompressedImage(frame_id="camera_optical", format=fmt,
                                            data=cv2.imencode(ext, truth["image"])[1].tobytes())
            image.timestamp.FromNanoseconds(T0 + i)
            w.write_message("/camera/compressed", image, log_time=T0 + i + LATENCY, publish_time=T0 + i + LATENCY)
        bad = FoxgloveCompressedImage(frame_id="camera_optical", format="jpeg", data=b"garbage")
        w.write_message("/camera/compressed", bad, log_time=T0 + 2 + LATENCY, publish_time=T0 + 2 + LATENCY)
        raw = RawImage(frame_id="camera_optical", width=W, height=H, encoding="mono8", step=W + 3,
                       data=np.pad(truth["image"][..., 2], ((0, 0), (0, 3))).tobytes())
        raw.timestamp.FromNanoseconds(T0)
        w.write_message("/camera/raw", raw, log_time=T0, publish_time=T0)

        calibration = CameraCalibration(frame_id="camera_optical", width=W, height=H, distortion_model="plumb_bob",
                                        D=D.tolist(), K=K.reshape(-1).tolist())
        calibration.timestamp.FromNanoseconds(T0)
        w.write_message("/camera/calibration", calibration, log_time=T0, publish_time=T0)

        def frame_transform(parent, child, T):
            t, q = T[:3, 3], matrix_to_quaternion_xyzw(T[:3, :3])
            msg = FrameTransform(parent_frame_id=parent, child_frame_id=child)
            msg.translation.x, msg.translation.y, msg.translation.z = t
            msg.rotation.x, msg.rotation.y, msg.rotation.z, msg.rotation.w = q
            msg.timestamp.FromNanoseconds(T0)
            return msg

        w.write_message("/tf_static", FrameTransforms(transforms=[
            frame_transform("base_link", "lidar", truth["T"][0]),
            frame_transform("base_link", "camera_optical", truth["T"][1]),
        ]), log_time=T0, publish_time=T0)
        w.write_message("/lidar_mount", frame_transform("base_link", "lidar", truth["T"][2]),
                        log_time=T0 + 1, publish_time=T0 + 1)
    return path, truth
