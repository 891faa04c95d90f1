"""Distinct views counted from the vehicle's motion (pipeline.calibrate.views): real KITTI drives and exact moves."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.calibrate.views import count_views
from pipeline.config import ViewsConfig
from pipeline.core.geometry import euler_xyz_to_matrix, make_transform

UDACITY = "udacity_sfnd/images/KITTI/2011_09_26/velodyne_points/data"
PERIOD_NS = 103_725_813


def _scans(realdata, n: int = 10) -> list[np.ndarray]:
    return [np.fromfile(realdata / UDACITY / f"{k:010d}.bin", np.float32).reshape(-1, 4)[:, :3] for k in range(n)]


def _seen_from(scan: np.ndarray, T: np.ndarray) -> np.ndarray:
    return (scan.astype(np.float64) - T[:3, 3]) @ T[:3, :3]


def test_the_slow_real_kitti_drive_is_one_view(realdata):
    """10 consecutive frames, ~0.2 m apart, traffic passing: thumbnails counted 8 views, the motion counts one."""
    views = count_views(_scans(realdata), np.arange(10) * PERIOD_NS, ViewsConfig())
    assert views.groups.tolist() == [0] * 10 and views.count == 1
    assert all(step.trusted for step in views.steps)
    assert 1.2 < views.travel_m() < 2.2  # 0.14-0.21 m per step by registration
    section = views.section()
    assert section["views"] == 1 and section["stretches"] == 1 and len(section["steps"]) == 9
    assert views.summary().startswith("10 frames show 1 distinct view by the vehicle's motion")


def test_views_split_at_the_travel_and_turn_limits(realdata):
    """One real scan seen from poses 0, 3, 6 and 9 m ahead, then turned 12 degrees: with 5 m / 10 deg the views are
    {0, 3 m}, {6, 9 m} and the turn."""
    scan = _scans(realdata, 1)[0]
    poses = [make_transform(np.eye(3), [x, 0.0, 0.0]) for x in (0.0, 3.0, 6.0, 9.0)]
    poses.append(poses[-1] @ make_transform(euler_xyz_to_matrix(0.0, 0.0, np.deg2rad(12.0)), [0.0, 0.0, 0.0]))
    clouds = [_seen_from(scan, T) for T in poses]
    views = count_views(clouds, np.arange(5) * 300_000_000, ViewsConfig())
    assert views.groups.tolist() == [0, 0, 1, 1, 2]
    loose = count_views(clouds, np.arange(5) * 300_000_000, ViewsConfig(min_travel_m=10.0, min_turn_deg=15.0))
    assert loose.groups.tolist() == [0, 0, 0, 0, 0]


def test_a_motion_faster_than_the_limit_is_not_trusted(realdata):
    scan = _scans(realdata, 1)[0]
    clouds = [scan, _seen_from(scan, make_transform(np.eye(3), [3.0, 0.0, 0.0]))]
    views = count_views(clouds, np.array([0, 10_000_000]), ViewsConfig())  # 3 m in 10 ms
    assert not views.steps[0].trusted and "faster than calibrate.views.max_speed_mps" in views.steps[0].why
    assert views.groups.tolist() == [0, 1] and views.stretches.tolist() == [0, 1]


def test_throttled_views_of_different_streets_are_distinct(realdata):
    from pipeline.io.pcd import read_pcd

    pcd = sorted((realdata / "claim" / "example_dataset" / "KITTI" / "pcd").iterdir())[:4]
    views = count_views([read_pcd(p).points[:, :3] for p in pcd], np.arange(4) * 19_200_000_000, ViewsConfig())
    assert views.groups.tolist() == [0, 1, 2, 3] and not any(step.trusted for step in views.steps)
    assert all("overlap" in step.why for step in views.steps)


def test_copies_of_one_scan_are_one_view_and_times_must_match_clouds():
    rng = np.random.default_rng(3)
    scan = np.c_[rng.uniform(-20, 20, (4000, 2)), rng.uniform(-1.5, 3.0, 4000)]
    assert count_views([scan] * 3, np.arange(3) * PERIOD_NS, ViewsConfig()).groups.tolist() == [0, 0, 0]
    with pytest.raises(ValueError, match="3 clouds but 2 times"):
        count_views([scan] * 3, np.arange(2), ViewsConfig())
