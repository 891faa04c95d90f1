"""Evaluation's frame filter: perturbed points in view, counted exactly, and ``evaluate.min_points`` applied."""

from __future__ import annotations

import numpy as np

from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import make_transform
from pipeline.learn.evaluation import points_in_view

CAMERA = PinholeCamera.from_intrinsics(100.0, 100.0, 49.5, 29.5, None, 100, 60)


def test_points_in_view_counts_the_perturbed_cloud_in_the_native_image() -> None:
    cloud = np.array([[0.0, 0.0, 10.0], [4.0, 0.0, 10.0], [-4.9, 0.0, 10.0], [0.0, 0.0, -1.0]])  # u 49.5, 89.5, 0.5
    identity, shifted = np.eye(4), make_transform(np.eye(3), [1.0, 0.0, 0.0])  # 10 px right: 89.5 -> 99.5 leaves
    counts = points_in_view([cloud, cloud], np.stack([identity, shifted]), [CAMERA, CAMERA])
    assert counts.tolist() == [3, 2]
    assert points_in_view([], np.zeros((0, 4, 4)), []).tolist() == []
