"""Pairing scans with camera frames: nearest by header stamp within the tolerance, log-time fallback, even selection."""

import numpy as np

from pipeline.data.pairing import pair_nearest, select_evenly

MS = 1_000_000
T0 = 1_700_000_000 * 1_000_000_000


def test_nearest_image_by_header_stamp_within_tolerance():
    scans = T0 + np.arange(5) * 100 * MS
    images = T0 + np.array([12, 95, 230, 290, 412]) * MS  # scan 2 (200) is 30 ms from 230, beyond 25 ms
    warnings: list[str] = []
    p = pair_nearest(scans, scans + 30 * MS, images, images + 5 * MS, 25 * MS, warnings)
    assert p.clock == "header.stamp" and warnings == []
    np.testing.assert_array_equal(p.scans, [0, 1, 3, 4])
    np.testing.assert_array_equal(p.images, [0, 1, 3, 4])
    np.testing.assert_array_equal(p.offsets_ns, np.array([12, -5, -10, 12]) * MS)
    assert p.unpaired_scans == 1


def test_unsorted_images_and_a_tie_takes_the_earlier_frame():
    scans = np.array([T0 + 100 * MS])
    images = np.array([T0 + 110 * MS, T0 + 90 * MS])
    p = pair_nearest(scans, scans, images, images, 20 * MS, [])
    np.testing.assert_array_equal(p.images, [1])
    np.testing.assert_array_equal(p.offsets_ns, [-10 * MS])


def test_zero_stamps_fall_back_to_log_time_with_a_warning():
    scans = np.arange(3) * 100 * MS + T0
    warnings: list[str] = []
    p = pair_nearest(np.zeros(3, np.int64), scans, np.zeros(3, np.int64), scans + 3 * MS, 10 * MS, warnings)
    assert p.clock == "log_time" and len(p) == 3
    assert "log time" in warnings[0]


def test_stamps_on_different_clocks_fall_back_to_log_time():
    logs = T0 + np.arange(4) * 100 * MS
    boot = np.arange(4) * 100 * MS + 5 * 1_000_000_000  # LiDAR stamped in time since boot
    warnings: list[str] = []
    p = pair_nearest(boot, logs, logs - 20 * MS, logs + 2 * MS, 10 * MS, warnings)
    assert p.clock == "log_time" and "different clocks" in warnings[0]
    np.testing.assert_array_equal(p.offsets_ns, [2 * MS] * 4)


def test_no_images_gives_no_pairs():
    p = pair_nearest(np.array([T0]), np.array([T0]), np.zeros(0, np.int64), np.zeros(0, np.int64), MS, [])
    assert len(p) == 0 and p.unpaired_scans == 1


def test_select_evenly_keeps_first_and_last():
    np.testing.assert_array_equal(select_evenly(10, 4), [0, 3, 6, 9])
    np.testing.assert_array_equal(select_evenly(3, 5), [0, 1, 2])
    np.testing.assert_array_equal(select_evenly(5, 1), [0])
