"""One synthetic drive end to end: the report, held axes, the score gate, user inputs, and drives that cannot
be calibrated."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader

from pipeline.calibrate.drive import calibrate_drive
from pipeline.calibrate.gate import CANDIDATES
from pipeline.calibrate.user_inputs import CalibrationError, DriveOptions
from pipeline.core.geometry import invert_transform
from pipeline.errors import InputError
from pipeline.io.mcap_reader import DriveError
from pipeline.io.tf_tree import TransformTreeError
from tests.calibrate.drives import (
    AXES,
    CPU,
    LEARNED,
    REFINING,
    SETTINGS,
    SYNTH,
    as_foxglove,
    chain_of,
    poison_clouds,
    rewrite_drive,
    rewrite_validation,
)


def test_report_of_a_synthetic_drive(drive, models, tmp_path):
    path, truth = drive
    report_path = tmp_path / "out" / "report.json"
    report_path.parent.mkdir()
    report = calibrate_drive(path, report_path, chain_of(models), SETTINGS, DriveOptions(), CPU)
    assert json.loads(report_path.read_text()) == json.loads(json.dumps(report))
    for key in ("schema_version", "drive", "frames", "camera", "initial", "result", "correction", "uncertainty",
                "quality", "models", "ros", "overlays", "warnings", "runtime_s", "calibpipe_version"):
        assert key in report
    # /tf_static holds base_link -> velodyne and base_link -> camera: the initial guess is their chain
    np.testing.assert_allclose(report["initial"]["T_cam_lidar"], truth["T_cam_lidar_initial"]["matrix"], atol=1e-9)
    frames = report["frames"]
    assert frames["scans"] == frames["images"] == frames["pairs"] == SYNTH.drive_frames
    assert frames["used"] == SYNTH.drive_frames and frames["pairing_clock"] == "header.stamp"
    assert abs(frames["time_offset_ms"]["median"] - SYNTH.time_offset_ms) < 4 * SYNTH.time_jitter_ms
    assert report["camera"]["width"] == SYNTH.width and report["camera"]["source"].endswith("camera_info")
    assert [m["stage"] for m in report["models"]] == ["50cm_5deg", "20cm_2deg"]
    assert 0 < report["uncertainty"]["inlier_fraction"] <= 1
    # the gate: the result is the refined estimate only when it scores higher on held-out frames; otherwise exactly
    # the initial guess
    q, v = report["quality"], report["quality"]["validation"]
    assert set(q["candidates"]) == set(CANDIDATES)
    assert v["units"] == "frames" and v["effective_frames"] == v["frames"] == frames["used"] == 6
    assert v["folds"] == 5 and len(v["fold_choices"]) == 5 and v["held_out_units"] == 6
    gains = {name: c["gain"] for name, c in q["candidates"].items() if c["gain"] is not None and c["gain"] > 0}
    held_out_passes = v["held_out_gain"] > 0 and v["held_out_t"] is not None and v["held_out_t"] >= SETTINGS.min_score_t
    assert q["accepted"] == (bool(gains) and held_out_passes)
    assert report["result"]["refined"] == (max(gains, key=gains.get) if q["accepted"] else None)
    if not q["accepted"]:
        np.testing.assert_array_equal(report["result"]["T_cam_lidar"], report["initial"]["T_cam_lidar"])
        assert report["correction"]["translation_norm_cm"] < 1e-9 and any(
            "keeping the initial" in w for w in report["warnings"]
        )
    np.testing.assert_allclose(np.array(report["result"]["T_lidar_cam"]) @ np.array(report["result"]["T_cam_lidar"]),
                               np.eye(4), atol=1e-12)
    # ROS snippets publish the camera under its parent in the tree (base_link), consistent with the result
    assert report["ros"]["parent_frame"] == "base_link" and report["ros"]["child_frame"] == truth["camera_frame"]
    assert report["ros"]["static_transform_publisher"].startswith("ros2 run tf2_ros static_transform_publisher")
    assert report["overlays"] == [f"report_{kind}_{k}.png" for k in range(3) for kind in ("overlay", "edges")]
    for name in report["overlays"]:
        image = cv2.imread(str(report_path.parent / name))
        side_by_side = name.startswith("report_overlay")
        assert image.shape == (SYNTH.height, 3 * SYNTH.width + 16 if side_by_side else SYNTH.width, 3)  # 3 panels
    assert report["uncertainty"]["held_axes"] == [] and None not in report["uncertainty"]["spread_rotation_deg"]
    assert report["models"][0]["applied_axes"] == list(AXES) and report["models"][0]["validation"] == LEARNED


def test_axes_a_model_did_not_learn_keep_the_initial_guess(drive, models, tmp_path):
    # the first model learned only pitch and the vertical offset y, the second only yaw; x, z and roll are held
    figures = {"50cm_5deg": {"error": {"x": 25.0, "y": 11.0, "z": 24.0, "roll": 2.4, "pitch": 0.7, "yaw": 2.5},
                             "baseline": {"x": 25.0, "y": 25.0, "z": 25.0, "roll": 2.5, "pitch": 2.5, "yaw": 2.5}},
               "20cm_2deg": {"error": {"x": 10.0, "y": 10.0, "z": 10.0, "roll": 1.0, "pitch": 1.0, "yaw": 0.5},
                             "baseline": {"x": 10.0, "y": 10.0, "z": 10.0, "roll": 1.0, "pitch": 1.0, "yaw": 1.0}}}
    folder = tmp_path / "models"
    for stage, validation in figures.items():
        rewrite_validation(models / stage, folder / stage, validation)
    chain = chain_of(folder)
    assert [list(m) for m in chain.axis_masks] == [[False, True, False, False, True, False],
                                                     [False, False, False, False, False, True]]
    assert chain.held_axes == ["x", "z", "roll"]
    path, _ = drive
    report = calibrate_drive(path, tmp_path / "report.json", chain, SETTINGS, DriveOptions(), CPU)
    proposed = report["quality"]["proposed_correction"]
    # per frame the held roll stays exactly 0 (Rz(yaw) @ Ry(pitch) has no roll); the SE(3) mean of the frames mixes
    # pitch and yaw only at second order: within the product of the largest pitch and yaw (radians)
    turns = np.deg2rad([frame["correction"]["rotation_deg"] for frame in report["frames"]["per_frame"]])
    assert np.abs(turns[:, 0]).max() < 1e-9
    assert abs(np.deg2rad(proposed["rotation_deg"][0])) < np.abs(turns[:, 1]).max() * np.abs(turns[:, 2]).max()
    u = report["uncertainty"]
    assert u["held_axes"] == ["x", "z", "roll"]
    assert u["spread_translation_cm"][0] is None and u["spread_translation_cm"][2] is None
    assert u["spread_rotation_deg"][0] is None and u["spread_translation_cm"][1] is not None
    assert any("no model of the chain learned x, z, roll" in w for w in report["warnings"])
    assert [m["applied_axes"] for m in report["models"]] == [["y", "pitch"], ["yaw"]]


def test_a_chain_that_learned_nothing_returns_the_initial_guess_exactly(drive, models, tmp_path):
    chain = chain_of(rewrite_validation(models, tmp_path / "models", {}))
    assert chain.held_axes == list(AXES)
    path, _ = drive
    report = calibrate_drive(path, tmp_path / "report.json", chain, SETTINGS, DriveOptions(), CPU)
    np.testing.assert_array_equal(report["result"]["T_cam_lidar"], report["initial"]["T_cam_lidar"])
    assert report["quality"]["proposed_correction"]["translation_norm_cm"] < 1e-9


def test_initial_file_overrides_tf_static(drive, models, tmp_path):
    path, truth = drive
    T = np.array(truth["T_cam_lidar"]["matrix"])
    (tmp_path / "initial.json").write_text(json.dumps({"T_cam_lidar": T.tolist()}))
    report = calibrate_drive(path, tmp_path / "r.json", chain_of(models), SETTINGS,
                             DriveOptions(initial=tmp_path / "initial.json"), CPU)
    np.testing.assert_array_equal(report["initial"]["T_cam_lidar"], T)
    assert report["initial"]["source"].startswith("--initial")
    assert report["ros"]["parent_frame"] == truth["lidar_frame"]  # no tree to place it in: camera under the LiDAR


def test_intrinsics_file_replaces_a_missing_camera_info(drive, models, tmp_path):
    path, truth = drive
    no_info = rewrite_drive(path, tmp_path / "no_info.mcap", drop=("/pylon_camera_node/camera_info",))
    with pytest.raises(CalibrationError, match="no .*CameraInfo.* --intrinsics FILE"):
        calibrate_drive(no_info, tmp_path / "r.json", chain_of(models), SETTINGS, DriveOptions(), CPU)
    assert not (tmp_path / "r.json").exists()
    reference = json.loads((Path(str(path).replace(".mcap", ".truth.json"))).read_text())
    with_info = calibrate_drive(path, tmp_path / "a.json", chain_of(models), SETTINGS, DriveOptions(), CPU)
    camera = with_info["camera"]
    (tmp_path / "camera.yaml").write_text(json.dumps({"width": camera["width"], "height": camera["height"],
                                                      "K": camera["K"], "D": camera["D"]}))
    report = calibrate_drive(no_info, tmp_path / "b.json", chain_of(models), SETTINGS,
                             DriveOptions(intrinsics=tmp_path / "camera.yaml"), CPU)
    assert report["camera"]["K"] == camera["K"] and reference["frames"] == SYNTH.drive_frames
    assert report["result"]["T_cam_lidar"] == with_info["result"]["T_cam_lidar"]


@pytest.mark.parametrize(
    "settings, options, error, message",
    [
        (
            replace(SETTINGS, pair_tolerance_ms=0.5),
            DriveOptions(),
            CalibrationError,
            r"no scan on /velodyne_points has a camera frame .* within 0.5 ms "
            r"\(header.stamp; the nearest is [0-9.]+ ms away\)",
        ),
        (
            replace(SETTINGS, min_frames=50),
            DriveOptions(),
            CalibrationError,
            r"only 6 usable scan-image pairs, fewer than calibrate.min_frames = 50",
        ),
        (
            replace(SETTINGS, min_points_in_view=10**7),
            DriveOptions(),
            CalibrationError,
            "6 with fewer than 10000000 points in view",
        ),
        (
            SETTINGS,
            DriveOptions(lidar_topic="/os1_cloud_node/points"),
            DriveError,
            r"/os1_cloud_node/points.*/velodyne_points",
        ),
    ],
)
def test_drives_that_cannot_be_calibrated_say_why(drive, models, tmp_path, settings, options, error, message):
    with pytest.raises(error, match=message):
        calibrate_drive(drive[0], tmp_path / "r.json", chain_of(models), settings, options, CPU)
    assert not (tmp_path / "r.json").exists()


def test_tf_static_without_a_path_between_the_frames(drive, models, tmp_path):
    path, truth = drive
    from pipeline.io.mcap_writer import DriveWriter

    with DriveWriter(tmp_path / "tf.mcap") as w:
        w.write_tf_static([("base_link", "velodyne", np.eye(4)), ("map", truth["camera_frame"], np.eye(4))], 1, 1)
    tf_only = tmp_path / "tf.mcap"
    with open(tf_only, "rb") as f:
        tf_payload = next(m.data for _, c, m in make_reader(f).iter_messages() if c.topic == "/tf_static")
    broken = rewrite_drive(
        path, tmp_path / "broken_tf.mcap", edit=lambda topic, data: tf_payload if topic == "/tf_static" else data
    )
    with pytest.raises(TransformTreeError, match=rf"from 'velodyne' to '{truth['camera_frame']}'"):
        calibrate_drive(broken, tmp_path / "r.json", chain_of(models), SETTINGS, DriveOptions(), CPU)


@pytest.mark.parametrize("field, value, message", [
    ("translation", {"x": float("nan"), "y": 0.0, "z": 0.0}, r"the translation \[nan, 0.0, 0.0\] is not finite"),
    ("rotation", {"x": 0.0, "y": 0.0, "z": 0.0, "w": 0.0}, r"quaternion_xyzw must be a non-zero finite 4-vector"),
])
def test_a_tf_static_transform_that_is_not_rigid_is_named(drive, models, tmp_path, field, value, message):
    path, truth = drive
    from mcap_ros2.writer import Writer as Ros2Writer

    from pipeline.io.ros2_schemas import SCHEMAS
    from pipeline.io.ros2_transforms import tf_message_from_rigid

    message_dict = tf_message_from_rigid([("base_link", "velodyne", np.eye(4)),
                                          ("base_link", truth["camera_frame"], np.eye(4))], 1)
    message_dict["transforms"][0]["transform"][field] = value
    with open(tmp_path / "tf.mcap", "wb") as f:
        writer = Ros2Writer(f)
        schema = writer.register_msgdef("tf2_msgs/msg/TFMessage", SCHEMAS["tf2_msgs/msg/TFMessage"])
        writer.write_message("/tf_static", schema, message_dict, log_time=1, publish_time=1)
        writer.finish()
    with open(tmp_path / "tf.mcap", "rb") as f:
        tf_payload = next(m.data for _, c, m in make_reader(f).iter_messages() if c.topic == "/tf_static")
    broken = rewrite_drive(path, tmp_path / "nan_tf.mcap",
                           edit=lambda topic, data: tf_payload if topic == "/tf_static" else data)
    with pytest.raises(DriveError, match=rf"message 0 of topic /tf_static: base_link -> velodyne: {message}"):
        calibrate_drive(broken, tmp_path / "r.json", chain_of(models), SETTINGS, DriveOptions(), CPU)
    assert not (tmp_path / "r.json").exists()


def test_images_that_do_not_decode_are_rejected_with_warnings(drive, models, tmp_path):
    path, _ = drive
    count = {"n": 0}

    def garble(topic, data):
        if topic.endswith("/compressed"):
            count["n"] += 1
            if count["n"] % 2 == 0:  # every second image: keep the CDR header and the JPEG's first bytes, zero the rest
                return data[:60] + bytes(len(data) - 60)
        return data

    garbled = rewrite_drive(path, tmp_path / "garbled.mcap", edit=garble)
    report = calibrate_drive(garbled, tmp_path / "r.json", chain_of(models), SETTINGS, DriveOptions(), CPU)
    assert report["frames"]["rejected"]["images_not_decoded"] == 3 and report["frames"]["used"] == 3
    assert sum("does not decode" in w or "not decode" in w for w in report["warnings"]) == 3


def test_non_finite_points_are_dropped_and_empty_scans_rejected(drive, models, tmp_path):
    path, _ = drive
    poisoned = poison_clouds(path, tmp_path / "nan.mcap", every_point_of={1, 4})
    report = calibrate_drive(poisoned, tmp_path / "r.json", chain_of(models), SETTINGS, DriveOptions(), CPU)
    assert report["frames"]["used"] == 4 and report["frames"]["rejected"]["too_few_points_in_view"] == 2
    assert [f["scan"] for f in report["frames"]["per_frame"]] == [0, 2, 3, 5]


def test_not_an_mcap_file(models, tmp_path):
    bad = tmp_path / "notes.mcap"
    bad.write_text("hello")
    with pytest.raises(InputError, match="not an MCAP file"):
        calibrate_drive(bad, tmp_path / "r.json", chain_of(models), SETTINGS, DriveOptions(), CPU)


def test_initial_guess_equals_the_written_transform_through_two_static_transforms(drive):
    path, truth = drive
    from pipeline.io.mcap_reader import DriveReader
    from pipeline.io.tf_tree import lookup

    with DriveReader(path) as reader:
        edges = reader.static_transforms()
    assert len(edges) == 2  # base_link -> velodyne, base_link -> camera
    T = lookup(edges, truth["camera_frame"], truth["lidar_frame"])
    np.testing.assert_allclose(T, truth["T_cam_lidar_initial"]["matrix"], atol=1e-9)
    np.testing.assert_allclose(invert_transform(T), invert_transform(np.array(truth["T_cam_lidar_initial"]["matrix"])),
                               atol=1e-9)


def test_a_truncated_drive_is_calibrated_on_what_can_be_read(drive, models, tmp_path):
    path, _ = drive
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.7)])
    report = calibrate_drive(cut, tmp_path / "r.json", chain_of(models), SETTINGS, DriveOptions(), CPU)
    assert report["drive"]["truncated"] and "truncated" in " ".join(report["warnings"])
    assert SETTINGS.min_frames <= report["frames"]["used"] < SYNTH.drive_frames


def test_the_same_drive_in_the_foxglove_profile_gives_the_same_report(drive, models, tmp_path):
    path, _ = drive
    ros2 = calibrate_drive(path, tmp_path / "ros2.json", chain_of(models), SETTINGS, DriveOptions(), CPU)
    fox = calibrate_drive(as_foxglove(path, tmp_path / "foxglove.mcap"), tmp_path / "fox.json", chain_of(models),
                          SETTINGS, DriveOptions(), CPU)
    assert {t["schema"] for t in fox["drive"]["topics"]} == {"foxglove.FrameTransforms", "foxglove.CameraCalibration",
                                                            "foxglove.CompressedImage", "foxglove.PointCloud"}
    np.testing.assert_allclose(fox["initial"]["T_cam_lidar"], ros2["initial"]["T_cam_lidar"], atol=1e-12)
    assert fox["camera"]["K"] == ros2["camera"]["K"]
    # the transforms went through quaternions once more: equal to rounding, which the network may amplify a little
    same = ("scan", "image", "stamp_ns", "points_in_view", "inlier")
    assert [{k: f[k] for k in same} for f in fox["frames"]["per_frame"]] == \
        [{k: f[k] for k in same} for f in ros2["frames"]["per_frame"]]
    np.testing.assert_allclose(fox["result"]["T_cam_lidar"], ros2["result"]["T_cam_lidar"], atol=1e-6)
    assert fox["quality"]["accepted"] == ros2["quality"]["accepted"]
    np.testing.assert_allclose(fox["quality"]["before"], ros2["quality"]["before"], atol=1e-6)


def test_with_hold_unobserved_the_axes_the_drive_does_not_constrain_keep_the_initial_guess(drive, models, tmp_path):
    path, _ = drive
    plain = calibrate_drive(path, tmp_path / "a.json", chain_of(models), SETTINGS, DriveOptions(), CPU)
    assert plain["uncertainty"]["observability"] is None and plain["uncertainty"]["held_axes"] == []  # not measured
    held = calibrate_drive(path, tmp_path / "b.json", chain_of(models), replace(SETTINGS, hold_unobserved=True),
                           DriveOptions(), CPU)
    seen = held["uncertainty"]["observability"]
    assert seen["evaluations"] == 73 and seen["score_noise"] >= 1e-3
    stds = seen["std_translation_cm"] + seen["std_rotation_deg"]
    unobserved = [axis for axis, std, limit in zip(AXES, stds, [5.0] * 3 + [0.5] * 3) if std is None or std > limit]
    assert seen["unobserved_axes"] == unobserved and unobserved  # the 192x120 drive leaves some axes unconstrained
    assert held["uncertainty"]["held_axes"] == unobserved
    assert any("does not constrain" in w and "the initial guess" in w for w in held["warnings"])
    correction = held["correction"]["translation_cm"] + held["correction"]["rotation_deg"]
    for axis, value in zip(AXES, correction):
        if axis in unobserved:
            assert abs(value) < 1e-9, (axis, value)  # kept at the initial guess, whatever the chain proposed
    spreads = held["uncertainty"]["spread_translation_cm"] + held["uncertainty"]["spread_rotation_deg"]
    assert [axis for axis, spread in zip(AXES, spreads) if spread is None] == unobserved


def test_the_refinement_reports_its_search_and_keeps_the_offsets_of_the_initial_guess(drive, models, tmp_path):
    """With calibrate.refine on (the default), after the chain: the report's refinement section, the held-out
    verdict on the refinement alone, and offsets that stay exactly the initial guess's (offset_levels 0)."""
    path, _ = drive
    report = calibrate_drive(path, tmp_path / "r.json", chain_of(models), REFINING, DriveOptions(), CPU)
    assert report["schema_version"] == 3
    r, q = report["refinement"], report["quality"]
    assert r["start"] == "chain" and set(r["searched_axes"]) <= {"roll", "pitch", "yaw"}
    assert {axis: r["held_axes"][axis] for axis in ("x", "y", "z")} == {
        axis: "not searched: calibrate.refine.offset_levels is 0" for axis in ("x", "y", "z")}
    assert [level["sigma_px"] for level in r["levels"][:3]] == [12.0, 6.0, 3.0]  # 4, 2, 1 x max(3, 192 / 160)
    assert all(level["objective_after"] >= level["objective_before"] for level in r["levels"])
    assert len(r["folds"]) == 5 and r["evaluations"] > sum(level["evaluations"] for level in r["levels"])
    assert all(sum(level["evaluations"] for level in fold["levels"]) == fold["evaluations"] for fold in r["folds"])
    assert set(q["candidates"]) == {"refined"} and q["validation"]["fold_choices"] is None
    np.testing.assert_allclose(report["correction"]["translation_cm"], 0.0, atol=1e-9)
    assert report["result"]["refined"] == ("refined" if q["accepted"] else None)
    assert report["runtime_s"]["refine"] > 0 and report["uncertainty"]["held_axes"][:3] == ["x", "y", "z"]
    assert any(w.startswith("kept at the initial guess by the refinement: x (chain ") for w in report["warnings"])


def test_without_a_chain_the_refinement_starts_from_the_initial_guess(drive, tmp_path):
    path, _ = drive
    report = calibrate_drive(path, tmp_path / "r.json", None, REFINING, DriveOptions(), CPU)
    assert report["refinement"]["start"] == "initial" and report["models"] == []
    assert all(frame["correction"] is None for frame in report["frames"]["per_frame"])
    assert report["quality"]["proposed_correction"]["angle_deg"] == 0.0
    with pytest.raises(CalibrationError, match="nothing to calibrate with: no trained models"):
        calibrate_drive(path, tmp_path / "s.json", None, SETTINGS, DriveOptions(), CPU)
    assert not (tmp_path / "s.json").exists()
