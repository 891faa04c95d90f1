"""The static transform tree: chains composed both ways, exact to 1e-12, and the error for disconnected frames."""

import numpy as np
import pytest

from pipeline.core.geometry import euler_xyz_to_matrix, invert_transform, make_transform
from pipeline.io.tf_tree import TransformTreeError, lookup


def _T(rx, ry, rz, t):
    return make_transform(euler_xyz_to_matrix(rx, ry, rz), t)


T_BASE_LIDAR = _T(0.01, -0.02, 0.3, [1.2, 0.1, 1.8])
T_BASE_CAM = _T(-1.6, 0.03, -1.5, [1.4, -0.2, 1.5])
T_CAM_OPTICAL = _T(-np.pi / 2, 0, -np.pi / 2, [0, 0, 0])


def test_two_edge_chain_through_a_common_parent():
    edges = [("base_link", "velodyne", T_BASE_LIDAR), ("base_link", "camera", T_BASE_CAM)]
    T = lookup(edges, "camera", "velodyne")
    np.testing.assert_allclose(T, invert_transform(T_BASE_CAM) @ T_BASE_LIDAR, atol=1e-12)
    np.testing.assert_allclose(lookup(edges, "velodyne", "camera"), invert_transform(T), atol=1e-12)


def test_three_edge_chain_down_to_an_optical_frame_and_leading_slashes():
    edges = [("/base_link", "/velodyne", T_BASE_LIDAR), ("base_link", "camera", T_BASE_CAM),
             ("camera", "camera_optical", T_CAM_OPTICAL)]
    T = lookup(edges, "camera_optical", "/velodyne")
    expected = invert_transform(T_CAM_OPTICAL) @ invert_transform(T_BASE_CAM) @ T_BASE_LIDAR
    np.testing.assert_allclose(T, expected, atol=1e-12)


def test_direct_edge_and_identity():
    edges = [("velodyne", "camera", T_BASE_CAM)]
    np.testing.assert_allclose(lookup(edges, "velodyne", "camera"), T_BASE_CAM, atol=0)
    np.testing.assert_array_equal(lookup(edges, "camera", "camera"), np.eye(4))


def test_republished_child_last_wins_with_a_warning():
    warnings: list[str] = []
    edges = [
        ("base_link", "camera", T_BASE_CAM),
        ("base_link", "camera", T_BASE_LIDAR),
        ("base_link", "velodyne", np.eye(4)),
    ]
    np.testing.assert_allclose(lookup(edges, "base_link", "camera", warnings), T_BASE_LIDAR, atol=1e-15)
    assert len(warnings) == 1 and "camera" in warnings[0]


def test_disconnected_frames_name_both_and_list_the_frames():
    edges = [("base_link", "velodyne", T_BASE_LIDAR), ("map", "camera", T_BASE_CAM)]
    with pytest.raises(
        TransformTreeError, match=r"from 'velodyne' to 'camera'.*frames: base_link, camera, map, velodyne"
    ):
        lookup(edges, "camera", "velodyne")
