"""Drives built from RELLIS-3D's real example frame (``../shared/realdata``): its image and one of its two LiDAR scans,
copied a few times as a parked vehicle would log them, with the 2020 or the 2021 extrinsic as the ``/tf_static``
guess; and the semantic label agreement that judges a result (:mod:`pipeline.calibrate.label_agreement`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pipeline.calibrate.label_agreement import label_agreement, transfer_labels
from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import invert_transform
from pipeline.io import rellis_files as rf
from pipeline.io.mcap_writer import DriveWriter
from pipeline.io.pointcloud2 import LAYOUTS

EXAMPLE = Path("utils") / "example"
START_NS = 1_581_624_663_149_000_000  # the example frame's stamp


@dataclass(frozen=True)
class RealFrame:
    image: np.ndarray  # BGR 1920 x 1200
    label_image: np.ndarray  # (1200, 1920) class ids
    camera: PinholeCamera
    clouds: dict[str, np.ndarray]  # "os1" / "vel" -> (N, 3) in that LiDAR's frame
    labels: dict[str, np.ndarray]  # ... their class ids (the Velodyne's from the Ouster's, -1 where none is near)
    T_cam: dict[tuple[str, str], np.ndarray]  # (lidar, "2020" / "2021") -> T_cam_lidar


def read_real_frame(realdata: Path) -> RealFrame:
    ex = realdata / "rellis3d" / EXAMPLE
    os1, labels = rf.read_bin(ex / "000104.bin"), rf.read_label(ex / "000104.label")
    valid = np.linalg.norm(os1[:, :3], axis=1) > 0
    os1, labels = os1[valid, :3].astype(np.float64), labels[valid]
    vel = rf.read_bin(ex / "vel000104.bin")[:, :3].astype(np.float64)
    T_os1_vel = rf.read_vel2os1_yaml(ex / "vel2os1.yaml")
    vel_labels = transfer_labels(os1, labels, (T_os1_vel[:3, :3] @ vel.T).T + T_os1_vel[:3, 3])
    camera = PinholeCamera.from_intrinsics(*rf.read_camera_info_txt(ex / "camera_info.txt"), rf.RELLIS_DISTORTION,
                                           1920, 1200)
    T_2021 = invert_transform(rf.read_transforms_yaml(ex / "transforms.yaml"))
    T_2020 = invert_transform(rf.read_transforms_yaml(realdata / "rellis3d_v1.0" / EXAMPLE / "transforms.yaml"))
    T_cam = {("os1", "2021"): T_2021, ("os1", "2020"): T_2020,
             ("vel", "2021"): T_2021 @ T_os1_vel, ("vel", "2020"): T_2020 @ T_os1_vel}
    return RealFrame(cv2.imread(str(ex / "frame000104-1581624663_149.jpg")),
                     cv2.imread(str(ex / "frame000104-1581624663_149.png"), cv2.IMREAD_UNCHANGED), camera,
                     {"os1": os1, "vel": vel}, {"os1": labels, "vel": vel_labels}, T_cam)


def write_real_drive(frame: RealFrame, out: Path, lidar: str, initial: str, copies: int = 3) -> Path:
    """``out`` (an MCAP drive): the frame ``copies`` times at 10 Hz, ``/tf_static`` camera <- LiDAR from the
    ``initial`` extrinsic, CameraInfo from RELLIS-3D's intrinsics."""
    cloud = np.zeros(len(frame.clouds[lidar]), dtype=LAYOUTS["velodyne"])
    cloud["x"], cloud["y"], cloud["z"] = frame.clouds[lidar].T.astype(np.float32)
    with DriveWriter(out) as writer:
        writer.write_tf_static([("lidar", "camera", invert_transform(frame.T_cam[lidar, initial]))], START_NS,
                               START_NS)
        for i in range(copies):
            stamp = START_NS + i * 100_000_000
            writer.write_cloud("/points", stamp, stamp, "lidar", cloud)
            writer.write_camera_info("/camera/camera_info", stamp, stamp, "camera", 1920, 1200, frame.camera.K,
                                     frame.camera.D)
            writer.write_compressed_image("/camera/image/compressed", stamp, stamp, "camera", frame.image,
                                          format="png")
    return out


def agreement(frame: RealFrame, lidar: str, T_cam_lidar: np.ndarray) -> float:
    """The share of the LiDAR's labelled in-view points whose class is their pixel's under ``T_cam_lidar``."""
    kept = frame.labels[lidar] >= 0
    return label_agreement(frame.clouds[lidar][kept], frame.labels[lidar][kept], frame.label_image, frame.camera,
                           T_cam_lidar)[0]
