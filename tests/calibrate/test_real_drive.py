"""Calibrating drives built from the real RELLIS-3D example frame, judged by semantic label agreement: a result is
never worse than the guess it started from (issue 16's acceptance check; its targets and the measured gap are in
docs/results.md)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pipeline.calibrate.drive import calibrate_drive
from pipeline.calibrate.user_inputs import DriveOptions
from tests.calibrate.drives import CPU, REFINING, chain_of
from tests.calibrate.real_drives import agreement, read_real_frame, write_real_drive

SETTINGS = replace(REFINING, min_frames=3)


@pytest.fixture(scope="module")
def real_frame(realdata):
    return read_real_frame(realdata)


@pytest.mark.parametrize("lidar", ["os1", "vel"])
@pytest.mark.parametrize("initial", ["2020", "2021"])
def test_refining_a_real_drive_never_lowers_the_label_agreement_of_its_guess(real_frame, lidar, initial, tmp_path):
    drive = write_real_drive(real_frame, tmp_path / "real.mcap", lidar, initial)
    report = calibrate_drive(drive, tmp_path / "r.json", None, SETTINGS, DriveOptions(), CPU)
    T_initial = real_frame.T_cam[lidar, initial]
    np.testing.assert_allclose(report["initial"]["T_cam_lidar"], T_initial, atol=1e-6)
    before = agreement(real_frame, lidar, T_initial)
    after = agreement(real_frame, lidar, np.array(report["result"]["T_cam_lidar"]))
    assert after >= before - 0.002
    assert report["quality"]["validation"]["units"] == "image strips"  # three copies are one view
    if initial == "2021":
        assert after >= {"os1": 0.767, "vel": 0.787}[lidar]


def test_with_the_chain_the_real_drive_is_not_made_worse_either(real_frame, models, tmp_path):
    drive = write_real_drive(real_frame, tmp_path / "real.mcap", "os1", "2020")
    report = calibrate_drive(drive, tmp_path / "r.json", chain_of(models), SETTINGS, DriveOptions(), CPU)
    assert report["refinement"]["start"] == "chain"
    assert agreement(real_frame, "os1", np.array(report["result"]["T_cam_lidar"])) >= 0.595


def test_the_no_return_cells_of_an_organised_cloud_are_left_out(real_frame, realdata, tmp_path):
    """RELLIS-3D's Ouster scan as its .bin holds it, 53,364 of its 131,072 cells (0, 0, 0): the selection reads the
    77,708 returns only, and counts the same points in view as from the returns alone."""
    from pipeline.calibrate.selection import select_frames
    from pipeline.io import rellis_files as rf

    organised = rf.read_bin(realdata / "rellis3d" / "utils" / "example" / "000104.bin")[:, :3].astype(np.float64)
    assert (~organised.any(axis=1)).sum() == 53_364
    with_zeros = replace(real_frame, clouds={**real_frame.clouds, "os1": organised})
    selection = select_frames(write_real_drive(with_zeros, tmp_path / "zeros.mcap", "os1", "2021"), SETTINGS,
                              DriveOptions())
    returns = select_frames(write_real_drive(real_frame, tmp_path / "returns.mcap", "os1", "2021"), SETTINGS,
                            DriveOptions())
    assert [len(xyz) for xyz in selection.clouds_xyz] == [77_708] * 3
    assert all(xyz.any(axis=1).all() for xyz in selection.clouds_xyz)
    np.testing.assert_array_equal(selection.in_view, returns.in_view)
