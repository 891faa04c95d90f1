"""Real frames for the calibrate tests and measurements (``../shared/realdata``): drives built from RELLIS-3D's
example frame (its image and one of its two LiDAR scans, copied a few times as a parked vehicle would log them, with
the 2020 or the 2021 extrinsic as the ``/tf_static`` guess), the semantic label agreement that judges a result
(:mod:`pipeline.calibrate.label_agreement`), and KITTI object frames with their trusted calibration."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pipeline.calibrate.label_agreement import label_agreement, transfer_labels
from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import invert_transform, make_transform
from pipeline.io import rellis_files as rf
from pipeline.io.mcap_writer import DriveWriter
from pipeline.io.pointcloud2 import LAYOUTS

EXAMPLE = Path("utils") / "example"
KITTI_TRAINING = Path("kitti_object_vis/data/object/training")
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


def read_kitti_frame(realdata: Path, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, PinholeCamera,
                                                         np.ndarray]:
    """KITTI object training frame ``index``: image, velodyne xyz ``(N, 3)`` float64, the ring of each point (the count
    of azimuth wraps before it in the file's scan order), the rectified left colour camera and its
    ``T_cam2_velo = [I | K^-1 P2[:, 3]] R0 Tr``."""
    base = realdata / KITTI_TRAINING
    image = cv2.imread(str(base / "image_2" / f"{index:06d}.png"))
    xyz = np.fromfile(base / "velodyne" / f"{index:06d}.bin", np.float32).reshape(-1, 4)[:, :3].astype(np.float64)
    azimuth = np.arctan2(xyz[:, 1], xyz[:, 0])
    ring = np.concatenate([[0], np.cumsum(np.abs(np.diff(azimuth)) > np.pi)])
    values = {}
    for line in (base / "calib" / f"{index:06d}.txt").read_text().splitlines():
        if ":" in line:
            key, numbers = line.split(":", 1)
            values[key] = np.array(numbers.split(), dtype=np.float64)
    P2 = values["P2"].reshape(3, 4)
    R0 = make_transform(values["R0_rect"].reshape(3, 3), np.zeros(3))
    Tr = np.vstack([values["Tr_velo_to_cam"].reshape(3, 4), [0.0, 0.0, 0.0, 1.0]])
    T = make_transform(np.eye(3), np.linalg.solve(P2[:, :3], P2[:, 3])) @ R0 @ Tr
    return image, xyz, ring, PinholeCamera(P2[:, :3], np.zeros(5), image.shape[1], image.shape[0]), T
