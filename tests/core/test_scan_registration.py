"""The motion between two scans by registration, and its overlap check, on real KITTI scans and exact transforms."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.core.geometry import euler_xyz_to_matrix, make_transform
from pipeline.core.scan_registration import register_scans, structure_points

UDACITY = "udacity_sfnd/images/KITTI/2011_09_26/velodyne_points/data"


def _scan(realdata, k: int) -> np.ndarray:
    return np.fromfile(realdata / UDACITY / f"{k:010d}.bin", np.float32).reshape(-1, 4)[:, :3].astype(np.float64)


def test_structure_points_leave_out_the_ground_and_far_points():
    ground = np.c_[np.linspace(-10, 10, 100), np.zeros(100), np.full(100, -1.7)]
    wall = np.c_[np.full(20, 5.0), np.zeros(20), np.linspace(-1.0, 1.0, 20)]
    far = np.array([[60.0, 0.0, 1.0]])
    kept = structure_points(np.vstack([ground, wall, far]))
    np.testing.assert_array_equal(kept, wall[wall[:, 2] > -1.7 + 0.4])


def test_a_real_scan_moved_by_a_known_transform_registers_back_to_it(realdata):
    scan = _scan(realdata, 0)
    T = make_transform(euler_xyz_to_matrix(0.0, 0.0, np.deg2rad(4.0)), [1.2, -0.4, 0.05])  # later pose in earlier
    later = (scan - T[:3, 3]) @ T[:3, :3]  # the same world seen from pose T
    motion = register_scans(scan, later)
    assert motion.travel_m == pytest.approx(np.linalg.norm(T[:3, 3]), abs=0.02)
    assert motion.turn_deg == pytest.approx(4.0, abs=0.05)
    np.testing.assert_allclose(motion.T_earlier_later, T, atol=0.02)
    assert motion.overlap > 0.95 and motion.moving_fraction < 0.05


def test_consecutive_real_scans_overlap_and_different_streets_do_not(realdata):
    """udacity_sfnd frames 0 and 1: 0.1 s apart, ~0.2 m of creeping; claim views 0 and 1: ~19 s apart, another
    street, which GICP registers as 'converged' all the same."""
    from pipeline.io.pcd import read_pcd

    step = register_scans(_scan(realdata, 0), _scan(realdata, 1))
    assert 0.1 < step.travel_m < 0.3 and step.turn_deg < 0.2 and step.overlap > 0.9
    pcd = realdata / "claim" / "example_dataset" / "KITTI" / "pcd"
    first, second = sorted(pcd.iterdir())[:2]
    streets = register_scans(read_pcd(first).points[:, :3], read_pcd(second).points[:, :3])
    assert streets.overlap < 0.35
