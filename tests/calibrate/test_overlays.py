"""The images beside a report: overlays whose points leave the image visible, and the edge view."""

from __future__ import annotations

import numpy as np

from pipeline.calibrate.overlays import edge_view, overlay_image
from pipeline.core.geometry import make_transform
from tests.calibrate.test_edge_score import CAMERA, rectangle_image, rectangle_points


def test_overlay_points_are_single_pixels_at_small_sizes() -> None:
    image, xyz = rectangle_image(), rectangle_points(6.0)[0]
    out = overlay_image(image, xyz, CAMERA, np.eye(4), np.eye(4), accepted=True)
    left = out[:, : CAMERA.width]
    changed = np.any(left != image, axis=2)
    assert 0.1 < changed.mean() < 0.6  # points drawn, but most of the image still shows
    assert out.shape == (CAMERA.height, 2 * CAMERA.width + 8, 3)


def test_edge_view_marks_depth_edges_red_initial_green_result_yellow_both() -> None:
    image, xyz = rectangle_image(), rectangle_points(6.0)[0]
    moved = make_transform(np.eye(3), [0.2, 0.0, 0.0])  # 30 px right at the rectangle's 2 m
    same = edge_view(image, xyz, CAMERA, np.eye(4), np.eye(4))
    yellow = (same[:, :, 2] == 255) & (same[:, :, 1] == 255)
    assert yellow.any() and not ((same[:, :, 2] == 255) & (same[:, :, 1] < 255)).any()
    apart = edge_view(image, xyz, CAMERA, np.eye(4), moved)
    red = (apart[:, :, 2] == 255) & (apart[:, :, 1] < 255)
    green = (apart[:, :, 1] == 255) & (apart[:, :, 2] < 255)
    assert red.any() and green.any()
    assert set(np.nonzero(red)[1]) == {100, 219}  # the rectangle's silhouette columns
    assert {130, 249} <= set(np.nonzero(green)[1])  # 30 px to the right under the result (20 cm at 2 m)
    grey = same[:, :, 0]
    assert set(np.unique(grey[~yellow])) <= {0, 127}  # image edges at half brightness, black elsewhere
