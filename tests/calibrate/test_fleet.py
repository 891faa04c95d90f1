"""A batch per vehicle (:mod:`pipeline.calibrate.fleet`): vehicle ids, time order, spread, and the drift flag."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer

from pipeline.calibrate.fleet import fleet_section
from pipeline.config import FleetConfig
from pipeline.core.geometry import euler_xyz_to_matrix, make_transform
from pipeline.data.vehicles import vehicle_of

T_TRUE = make_transform(euler_xyz_to_matrix(-1.5, 0.02, -1.55), np.array([0.05, -0.3, -0.1]))  # a camera-LiDAR mount


def _drive(name: str, start_s: float, yaw_deg: float, accepted: bool = True, own_deg: float = 0.05,
           x_cm: float = 0.0) -> tuple[dict, dict]:
    """A result row and its report: the mount turned by ``yaw_deg`` about the camera's z and moved ``x_cm``."""
    delta = make_transform(euler_xyz_to_matrix(0.0, 0.0, np.radians(yaw_deg)), np.array([x_cm / 100, 0.0, 0.0]))
    report = {"drive": {"start_ns": int(start_s * 1e9), "lidar_topic": "/velodyne_points"},
              "result": {"T_cam_lidar": (delta @ T_TRUE).tolist()},
              "uncertainty": {"spread_translation_cm": [1.0, 1.0, None], "spread_rotation_deg": [own_deg] * 3}}
    return {"drive": name, "status": "ok", "accepted": accepted}, report


def _section(drives: list[tuple[dict, dict]], vehicles: list[str | None], sigmas: float = 3.0) -> dict:
    rows, reports = zip(*drives)
    return fleet_section(list(rows), list(reports), vehicles, FleetConfig(drift_sigmas=sigmas))


def test_a_mounting_change_mid_fleet_is_flagged_once_and_starts_a_new_reference():
    drives = [_drive("a3", 30, 0.0), _drive("a1", 10, 0.0), _drive("a2", 20, 0.02),  # given out of time order
              _drive("a4", 40, 1.0, accepted=False), _drive("a5", 50, 1.0), _drive("a6", 60, 1.01),
              _drive("b1", 15, 0.5)]
    fleet = _section(drives, ["A"] * 6 + ["B"])
    a = fleet["vehicles"]["A"]
    assert [r["drive"] for r in a["timeline"]] == ["a1", "a2", "a3", "a4", "a5", "a6"]
    assert [r["drift"] for r in a["timeline"]] == [False, False, False, False, True, False]
    assert a["timeline"][4]["drift_axes"] == ["yaw"] and a["drifts"] == 1
    assert a["timeline"][3]["offset"] is None  # not accepted: listed, never judged
    moved = a["timeline"][4]["moved"]["rotation_deg"][2]  # 1.0 deg from the mean of 0, 0.02, 0
    assert moved == pytest.approx(1.0 - 0.02 / 3, abs=1e-6)
    assert a["timeline"][5]["moved"]["rotation_deg"][2] == pytest.approx(0.01, abs=1e-6)  # against a5 alone
    offsets = [0.0, 0.02, 0.0, 1.0, 1.01]
    assert a["spread"]["rotation_deg"][2] == pytest.approx(np.std(offsets, ddof=1), abs=1e-6)
    assert a["accepted"] == 5 and a["drives"] == 6
    b = fleet["vehicles"]["B"]
    assert b["spread"] is None and b["timeline"][0]["moved"] is None  # one result: nothing to compare with


def test_a_move_within_the_combined_uncertainty_is_not_drift_and_held_axes_are_not_judged():
    # 0.12 deg with an own spread of 0.05: within 3 sigma (0.15), beyond 2 sigma (0.10)
    drives = [_drive("a1", 1, 0.0), _drive("a2", 2, 0.12)]
    assert not _section(drives, ["A", "A"])["vehicles"]["A"]["timeline"][1]["drift"]
    assert _section(drives, ["A", "A"], sigmas=2.0)["vehicles"]["A"]["timeline"][1]["drift_axes"] == ["yaw"]
    # z's own spread is null (held by the drive): a 50 cm move there is not judged; x at 1 cm spread is
    moved = [_drive("a1", 1, 0.0), _drive("a2", 2, 0.0, x_cm=10.0)]
    assert _section(moved, ["A", "A"])["vehicles"]["A"]["timeline"][1]["drift_axes"] == ["x"]


def test_the_segment_scatter_is_the_sample_standard_deviation_as_the_spread_is():
    # segment 0, 0.2 deg (mean 0.1, sample std 0.141) and an own spread of 0.1: sigma 0.173, a move of 0.47 is within
    # 3 sigma (0.52); the population std (0.1) would give 0.424 and flag it
    drives = [_drive(f"a{i}", i, yaw, own_deg=0.1) for i, yaw in enumerate((0.0, 0.2, 0.57))]
    assert [r["drift"] for r in _section(drives, ["A"] * 3)["vehicles"]["A"]["timeline"]] == [False, False, False]
    assert _section(drives, ["A"] * 3, sigmas=2.5)["vehicles"]["A"]["timeline"][2]["drift_axes"] == ["yaw"]


def test_failed_drives_are_left_out_and_drives_without_a_vehicle_are_unassigned():
    rows = [{"drive": "x", "status": "failed", "error": "boom"}, _drive("y", 1, 0.0)[0]]
    fleet = fleet_section(rows, [None, _drive("y", 1, 0.0)[1]], [None, None], FleetConfig())
    assert fleet["vehicles"] == {} and fleet["unassigned"] == ["y"] and fleet["vehicle_from"] == "folder"


def _mcap(path: Path, metadata: dict[str, str] | None) -> Path:
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        if metadata is not None:
            writer.add_metadata("fleet", metadata)
        writer.finish()
    return path


def test_the_vehicle_id_comes_from_the_folder_the_topic_or_the_metadata(tmp_path: Path):
    (tmp_path / "truck_07").mkdir()
    drive = _mcap(tmp_path / "truck_07" / "d.mcap", {"vehicle": "VIN123", "site": "yard"})
    assert vehicle_of(drive, "/velodyne_points", FleetConfig()) == "truck_07"
    assert vehicle_of(drive, "/truck_9/velodyne_points", FleetConfig(vehicle_from="topic")) == "truck_9"
    assert vehicle_of(drive, "/velodyne_points", FleetConfig(vehicle_from="topic")) is None  # no prefix
    assert vehicle_of(drive, None, FleetConfig(vehicle_from="metadata")) == "VIN123"
    assert vehicle_of(drive, None, FleetConfig(vehicle_from="metadata", metadata_key="site")) == "yard"
    assert vehicle_of(_mcap(tmp_path / "bare.mcap", None), None, FleetConfig(vehicle_from="metadata")) is None


def test_a_camera_that_turned_mid_fleet_is_flagged_after_the_turn_only(tmp_path: Path):
    """Six real drives of one vehicle whose tf_static keeps the first mounting (within 0.5 deg); after the third, the
    camera turns 2 deg about its optical axis. Calibrated with the refinement alone (no models), on 384x240 images:
    at the shared drives' 192x120 the per-axis verdict holds most turns of these drives (too few pixels per view)."""
    from dataclasses import replace

    from pipeline.calibrate.batch import calibrate_batch
    from pipeline.calibrate.user_inputs import DriveOptions
    from pipeline.core.geometry import sample_perturbation
    from pipeline.synth.drive import write_drive
    from pipeline.synth.rig import Rig, sample_rig
    from tests.calibrate.drives import REFINING, SYNTH

    before = sample_rig(np.random.default_rng(7))
    turn = make_transform(euler_xyz_to_matrix(0.0, 0.0, np.radians(2.0)), np.zeros(3))
    after = Rig(T_os1_cam=before.T_os1_cam @ np.linalg.inv(turn), T_os1_vel=before.T_os1_vel)
    logged = before.T_cam_os1 @ before.T_os1_vel
    rng = np.random.default_rng(3)
    for i in range(6):
        H, _ = sample_perturbation(rng, np.radians(0.5), 0.0)
        write_drive(tmp_path / "truck", i, replace(SYNTH, width=384, height=240), jobs=1,
                    rig=before if i < 3 else after, initial=H @ logged)
    summary = calibrate_batch(sorted((tmp_path / "truck").glob("*.mcap")), tmp_path / "out", [], REFINING,
                              DriveOptions())
    timeline = summary["fleet"]["vehicles"]["truck"]["timeline"]
    assert all(r["accepted"] for r in timeline) and [Path(r["drive"]).stem for r in timeline] == [
        f"drive_{i:02d}" for i in range(6)]
    assert not any(r["drift"] for r in timeline[:3])  # the first mounting: the refinement's scatter is no drift
    flagged = [r for r in timeline[3:] if r["drift"]]
    assert len(flagged) == 1 and flagged[0]["drift_axes"] == ["yaw"]  # the turn, once (a drive that holds yaw skips)
    assert flagged[0]["moved"]["rotation_deg"][2] > 1.0
