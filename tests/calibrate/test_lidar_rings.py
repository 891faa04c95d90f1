"""The rings of real LiDAR scans (tests/calibrate/lidar_rings.py): the elevation method against the scan order of the
ring-ordered HDL-64E ``.bin`` scans, the Ouster's organised order against its PLY's ``ring`` field, the VLP-32C's
datasheet elevations, and the scan order of the CLAIM PCDs.

Measured here: elevation rings equal the scan-order rings on 99.998-100% of the points of every ``.bin`` scan (the
table fitted on a scan of another recording); the count of wraps at +-180 deg equals them on 49-51% and the plain
elevation without the lasers' heights on 2%, so the 99.9% threshold separates a right method from a wrong one.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.core.lidar_beams import VLP32C_ELEVATIONS_DEG
from pipeline.io.pcd import read_pcd
from pipeline.io.rellis_files import OUSTER_PLY_DTYPE, read_bin
from tests.calibrate.lidar_rings import (
    elevation_rings,
    fit_lasers,
    fixed_table,
    organised_rings,
    scan_order_rings,
    wrap_count,
)

UDACITY = Path("udacity_sfnd/images/KITTI/2011_09_26/velodyne_points/data")
OBJECT = Path("kitti_object_vis/data/object/training/velodyne")
CLAIM = Path("claim/example_dataset/KITTI/pcd")
RELLIS = Path("rellis3d/utils/example")
AGREE = 0.999  # the share of points whose elevation ring is their scan-order ring (measured: 0.99998 or more)


def _bin(path: Path) -> np.ndarray:
    return read_bin(path)[:, :3].astype(np.float64)


@pytest.fixture(scope="module")
def scans(realdata) -> dict[str, dict[str, np.ndarray]]:
    """``{"udacity_sfnd": {file name: xyz}, "kitti_object_vis": ...}``: two recordings, 10 and 3 scans."""
    found = {folder.parts[0]: {path.name: _bin(path) for path in sorted((realdata / folder).glob("*.bin"))}
             for folder in (UDACITY, OBJECT)}
    assert [len(v) for v in found.values()] == [10, 3]
    return found


def test_the_bin_scans_are_64_turns_top_laser_first(scans):
    for name, xyz in {**scans["udacity_sfnd"], **scans["kitti_object_vis"]}.items():
        ring = scan_order_rings(xyz)
        assert ring.min() == 0 and ring.max() == 63, name
        assert np.all(np.diff(ring) >= 0), name  # one turn after the other
        assert np.bincount(ring).min() > 500, name
        table = fit_lasers(xyz, ring)
        assert np.all(np.diff(table.elevation_deg) < 0), name  # +2 to -25 deg, top first
        assert table.elevation_deg[0] == pytest.approx(1.9, abs=0.1) and table.elevation_deg[-1] == pytest.approx(
            -25.0, abs=0.1), name
        # the two blocks of 32 lasers: their origins about 0.21 and 0.12 m up the axis
        assert np.all(np.abs(table.h[:32] - 0.205) < 0.01) and np.all(np.abs(table.h[32:] - 0.12) < 0.01), name


@pytest.mark.parametrize(("fitted_on", "checked_on"), [(("udacity_sfnd", "0000000000.bin"), "kitti_object_vis"),
                                                       (("kitti_object_vis", "000000.bin"), "udacity_sfnd")])
def test_elevation_rings_agree_with_the_scan_order_of_another_recording(scans, fitted_on, checked_on):
    ref = scans[fitted_on[0]][fitted_on[1]]
    table = fit_lasers(ref, scan_order_rings(ref))
    for name, xyz in scans[checked_on].items():
        truth = scan_order_rings(xyz)
        agree = np.mean(elevation_rings(xyz, table, refits=0) == truth)
        assert agree >= AGREE, f"{name}: {agree:.5f}"
        assert np.mean(elevation_rings(xyz, table) == truth) >= AGREE, name
        # the check tells a wrong ring from a right one: the count of wraps at +-180 deg (one more on the right half
        # of every turn) and the elevation without the lasers' heights fail it
        assert np.mean(wrap_count(xyz) == truth) < 0.6, name
        no_height = fixed_table(table.elevation_deg)
        assert np.mean(elevation_rings(xyz, no_height, refits=0) == truth) < 0.5, name


def test_the_ouster_rings_are_its_ply_ring_field(realdata):
    ex = realdata / RELLIS
    xyz = read_bin(ex / "000104.bin")[:, :3].astype(np.float64)
    raw = (ex / "frame000104-1581624663_170.ply").read_bytes()
    body = raw[raw.index(b"end_header\n") + len(b"end_header\n"):]
    ply = np.frombuffer(body, dtype=OUSTER_PLY_DTYPE, count=len(xyz))
    np.testing.assert_array_equal(np.column_stack([ply["x"], ply["y"], ply["z"]]), xyz.astype(np.float32))
    ring = organised_rings(len(xyz), 64)
    np.testing.assert_array_equal(ring, ply["ring"])
    valid = np.linalg.norm(xyz, axis=1) > 0
    elevation = np.rad2deg(np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1])))
    median = np.array([np.median(elevation[valid & (ring == k)]) for k in range(64)])
    assert np.all(np.diff(median) < 0)  # top beam first


def test_the_velodyne_beams_are_its_datasheet_elevations(realdata):
    xyz = read_bin(realdata / RELLIS / "vel000104.bin")[:, :3].astype(np.float64)
    table = fixed_table(VLP32C_ELEVATIONS_DEG)
    ring = elevation_rings(xyz, table, refits=0)
    elevation = np.rad2deg(np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1])))
    off = np.abs(elevation - table.elevation_deg[ring])
    assert np.mean(off < 0.01) > 0.999
    assert np.bincount(ring, minlength=32).min() > 100


def test_the_claim_pcds_are_in_scan_order(realdata):
    """Each of the 64 turns from the forward axis is one laser: a cone fitted per 45 deg sector of azimuth holds its
    points (measured 94.5-99.99% of the points of the 20 clouds); where the car stood still (frame 556) the elevation
    method, whose cones are the whole turn's, agrees with the turns on every point but a few."""
    ref = _bin(realdata / UDACITY / "0000000000.bin")
    table = fit_lasers(ref, scan_order_rings(ref))
    for stem in ("000000", "000556", "001853", "003522"):
        xyz = read_pcd(realdata / CLAIM / f"{stem}.pcd").points.astype(np.float64)
        ring = scan_order_rings(xyz)
        assert ring.max() == 63 and np.bincount(ring).min() > 900, stem
        azimuth = np.arctan2(xyz[:, 1], xyz[:, 0])
        sector = np.minimum(((azimuth + np.pi) / (2 * np.pi) * 8).astype(int), 7)
        held = 0
        for s in range(8):
            inside = sector == s
            held += np.sum(elevation_rings(xyz[inside], fit_lasers(xyz[inside], ring[inside]), refits=0)
                           == ring[inside])
        assert held / len(xyz) > 0.94, stem
        if stem == "000556":
            assert np.mean(elevation_rings(xyz, table, refits=0) == ring) > 0.9999
