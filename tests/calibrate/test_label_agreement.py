"""Semantic label agreement: exact on a toy scene, and on the real RELLIS-3D example for both LiDARs."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.calibrate.label_agreement import label_agreement, transfer_labels
from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import invert_transform, make_transform
from pipeline.io import rellis_files as rf

CAMERA = PinholeCamera.from_intrinsics(100.0, 100.0, 49.5, 29.5, None, 100, 60)
EXAMPLE = Path("utils") / "example"


def test_agreement_counts_in_view_points_whose_pixel_class_matches() -> None:
    label_image = np.zeros((60, 100), np.uint8)
    label_image[:, 50:] = 7  # right half class 7
    # camera frame = LiDAR frame; points at depth 10 m straight ahead of columns 10, 30, 70, 90 and one behind
    xyz = np.array([[(u - 49.5) / 10.0, 0.0, 10.0] for u in (10, 30, 70, 90)] + [[0.0, 0.0, -5.0]])
    labels = np.array([0, 7, 7, 7, 7])
    assert label_agreement(xyz, labels, label_image, CAMERA, np.eye(4)) == (0.75, 4)
    shifted = make_transform(np.eye(3), [-4.0, 0.0, 0.0])  # 40 px left: 10 and 30 leave the image, 70 -> 30, 90 -> 50
    assert label_agreement(xyz, labels, label_image, CAMERA, shifted) == (0.5, 2)
    share, n = label_agreement(xyz[4:], labels[4:], label_image, CAMERA, np.eye(4))
    assert np.isnan(share) and n == 0
    with pytest.raises(ValueError, match="the label image is 99x60, the camera's is 100x60"):
        label_agreement(xyz, labels, label_image[:, :99], CAMERA, np.eye(4))


def test_transfer_takes_the_nearest_labelled_point_within_the_distance() -> None:
    source = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [5.0, 5.0, 5.0]])
    target = np.array([[0.05, 0.0, 0.0], [0.9, 0.1, 0.0], [3.0, 3.0, 3.0]])
    assert transfer_labels(source, np.array([3, 4, 9]), target, max_distance_m=0.2).tolist() == [3, 4, -1]


def test_the_real_rellis_frame_agrees_more_under_the_2021_extrinsic(realdata: Path) -> None:
    ex = realdata / "rellis3d" / EXAMPLE
    os1, labels = rf.read_bin(ex / "000104.bin"), rf.read_label(ex / "000104.label")
    valid = np.linalg.norm(os1[:, :3], axis=1) > 0
    vel = rf.read_bin(ex / "vel000104.bin")[:, :3]
    label_image = cv2.imread(str(ex / "frame000104-1581624663_149.png"), cv2.IMREAD_UNCHANGED)
    camera = PinholeCamera.from_intrinsics(*rf.read_camera_info_txt(ex / "camera_info.txt"), rf.RELLIS_DISTORTION,
                                           1920, 1200)
    T_2021 = invert_transform(rf.read_transforms_yaml(ex / "transforms.yaml"))
    T_2020 = invert_transform(rf.read_transforms_yaml(realdata / "rellis3d_v1.0" / EXAMPLE / "transforms.yaml"))
    T_os1_vel = rf.read_vel2os1_yaml(ex / "vel2os1.yaml")
    os1_2021, _ = label_agreement(os1[valid, :3], labels[valid], label_image, camera, T_2021)
    os1_2020, _ = label_agreement(os1[valid, :3], labels[valid], label_image, camera, T_2020)
    assert os1_2021 == pytest.approx(0.769, abs=0.002) and os1_2020 == pytest.approx(0.597, abs=0.002)
    vel_labels = transfer_labels(os1[valid, :3], labels[valid], (T_os1_vel[:3, :3] @ vel.T).T + T_os1_vel[:3, 3])
    kept = vel_labels >= 0
    vel_2021, n = label_agreement(vel[kept], vel_labels[kept], label_image, camera, T_2021 @ T_os1_vel)
    vel_2020, _ = label_agreement(vel[kept], vel_labels[kept], label_image, camera, T_2020 @ T_os1_vel)
    assert n > 2500 and vel_2021 == pytest.approx(0.789, abs=0.005) and vel_2020 == pytest.approx(0.625, abs=0.005)
