"""``calibpipe calibrate``: one synthetic drive end to end, the report, the score gate, batches, and bad input.

The drives are real ROS 2 MCAP files rendered by the synthetic world; the models are real (untrained, seeded) LCCNet
networks saved as the train stage saves them, so the chain runs for real; their corrections are arbitrary, which is
what the score gate is for. Error drives are rewritten copies of the synthetic one (a topic dropped, images garbled).
"""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from mcap.reader import make_reader
from mcap.writer import Writer

from pipeline.calibrate.drive import calibrate_drive
from pipeline.calibrate.user_inputs import CalibrationError, DriveOptions
from pipeline.calibrate.batch import calibrate_batch, expand_drives, report_paths
from pipeline.cli import main
from pipeline.config import CalibrateConfig, Config, ModelConfig, PrecomputeConfig, StageRange, SynthConfig
from pipeline.io.mcap_reader import DriveError
from pipeline.errors import InputError
from pipeline.core.geometry import invert_transform
from pipeline.learn.model.lccnet import LCCNet
from pipeline.calibrate.chain import ModelChain
from pipeline.learn.model_file import ModelFileError, load_model
from pipeline.calibrate.gate import CANDIDATES
from pipeline.synth.drive import write_drive
from pipeline.io.tf_tree import TransformTreeError
from pipeline.learn.model_file import model_contents

AXES = ("x", "y", "z", "roll", "pitch", "yaw")
# validation figures that count every axis as learned, so these untrained models move all six
LEARNED = {"error": {axis: 1.0 for axis in AXES}, "baseline": {axis: 25.0 for axis in AXES}}
SYNTH = SynthConfig(seed=3, drive_frames=6, width=192, height=120, drive_lidar_layout="velodyne", drive_image="jpeg")
SETTINGS = CalibrateConfig(min_frames=3, min_points_in_view=50, batch_size=4, threads=1, device="cpu")
CPU = torch.device("cpu")


@pytest.fixture(scope="module")
def drive(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("drives")
    truth = write_drive(out, 0, SYNTH, jobs=1)
    return out / "drive_00.mcap", truth


@pytest.fixture(scope="module")
def models(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("models")
    config = Config(precompute=PrecomputeConfig(input_height=48, input_width=80),
                    model=ModelConfig(width_multiplier=0.125, feature_stride=16))
    for i, stage in enumerate([StageRange("50cm_5deg", 0.5, 5.0, 1), StageRange("20cm_2deg", 0.2, 2.0, 1)]):
        torch.manual_seed(i)
        network = LCCNet.from_config(config, load_rgb_weights=False)
        (folder / stage.name).mkdir()
        torch.save(model_contents(network, stage, f"key{i}", config, LEARNED), folder / stage.name / "model.pt")
    return folder


def test_the_offsets_pretraining_network_is_never_chained(models: Path, tmp_path: Path) -> None:
    """A train cache folder passed as --models also holds the model.pt of each train.pretrain phase (trained
    without rotation); the chain skips them."""
    folder = tmp_path / "train"
    shutil.copytree(models, folder)
    state = torch.load(folder / "20cm_2deg" / "model.pt", weights_only=False)
    (folder / "pretrain").mkdir()
    torch.save({**state, "stage": "pretrain_xz", "max_translation_m": 1.5, "max_rotation_deg": 0.0},
               folder / "pretrain" / "model.pt")
    assert [m.stage for m in _chain(folder).models] == ["50cm_5deg", "20cm_2deg"]


def test_the_chain_can_start_at_a_narrower_range(models: Path) -> None:
    files = [load_model(p, CPU) for p in sorted(models.rglob("model.pt"))]
    assert [m.stage for m in ModelChain(files, 0.1, "20cm_2deg").models] == ["20cm_2deg"]
    assert [m.stage for m in ModelChain(files, 0.1, "50cm_5deg").models] == ["50cm_5deg", "20cm_2deg"]
    with pytest.raises(ModelFileError, match=r"^calibrate.start_stage: no model of the range 'wide' \(the models are of: "
                                             r"50cm_5deg, 20cm_2deg\)$"):
        ModelChain(files, 0.1, "wide")


def _chain(models: Path) -> ModelChain:
    return ModelChain([load_model(p, CPU) for p in sorted(models.rglob("model.pt"))], SETTINGS.min_axis_gain)


def _rewrite(src: Path, dst: Path, drop: tuple[str, ...] = (), edit=None) -> Path:
    """Copy a drive message by message (same schemas, channels and times), dropping topics or editing payloads."""
    with open(src, "rb") as f_in, open(dst, "wb") as f_out:
        reader = make_reader(f_in)
        writer = Writer(f_out)
        writer.start(profile=reader.get_header().profile, library="test")
        schemas, channels = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.topic in drop:
                continue
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(channel.topic, channel.message_encoding,
                                                               schemas[schema.id], channel.metadata)
            data = edit(channel.topic, message.data) if edit else message.data
            writer.add_message(channels[channel.id], message.log_time, data, message.publish_time, message.sequence)
        writer.finish()
    return dst


def test_report_of_a_synthetic_drive(drive, models, tmp_path):
    path, truth = drive
    report_path = tmp_path / "out" / "report.json"
    report_path.parent.mkdir()
    report = calibrate_drive(path, report_path, _chain(models), SETTINGS, DriveOptions(), CPU)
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
    # the gate: the result is the refined estimate only when it scores higher; otherwise exactly the initial guess
    q = report["quality"]
    assert set(q["candidates"]) == set(CANDIDATES)
    passing = {name: c["gain"] for name, c in q["candidates"].items()
               if c["gain"] is not None and c["gain"] > 0 and c["t"] is not None and c["t"] >= SETTINGS.min_score_t}
    assert report["result"]["refined"] == (max(passing, key=passing.get) if passing else None)
    assert q["accepted"] == bool(passing)
    if not q["accepted"]:
        np.testing.assert_array_equal(report["result"]["T_cam_lidar"], report["initial"]["T_cam_lidar"])
        assert report["correction"]["translation_norm_cm"] < 1e-9 and any("keeping the initial" in w for w in report["warnings"])
    np.testing.assert_allclose(np.array(report["result"]["T_lidar_cam"]) @ np.array(report["result"]["T_cam_lidar"]),
                               np.eye(4), atol=1e-12)
    # ROS snippets publish the camera under its parent in the tree (base_link), consistent with the result
    assert report["ros"]["parent_frame"] == "base_link" and report["ros"]["child_frame"] == truth["camera_frame"]
    assert report["ros"]["static_transform_publisher"].startswith("ros2 run tf2_ros static_transform_publisher")
    for name in report["overlays"]:
        image = cv2.imread(str(report_path.parent / name))
        assert image.shape == (SYNTH.height, 2 * SYNTH.width + 8, 3)
    assert len(report["overlays"]) == 3
    assert report["uncertainty"]["held_axes"] == [] and None not in report["uncertainty"]["spread_rotation_deg"]
    assert report["models"][0]["applied_axes"] == list(AXES) and report["models"][0]["validation"] == LEARNED


def _rewrite_validation(models: Path, out: Path, validation: dict) -> Path:
    """Copies of the model files under ``models`` into ``out`` with other validation figures."""
    for path in sorted(models.rglob("model.pt")):
        state = torch.load(path, weights_only=False)
        state["validation"] = validation
        target = out / path.relative_to(models)
        target.parent.mkdir(parents=True, exist_ok=True)
        torch.save(state, target)
    return out


def test_axes_a_model_did_not_learn_keep_the_initial_guess(drive, models, tmp_path):
    # the first model learned only pitch and the vertical offset y, the second only yaw; x, z and roll are held
    figures = {"50cm_5deg": {"error": {"x": 25.0, "y": 11.0, "z": 24.0, "roll": 2.4, "pitch": 0.7, "yaw": 2.5},
                             "baseline": {"x": 25.0, "y": 25.0, "z": 25.0, "roll": 2.5, "pitch": 2.5, "yaw": 2.5}},
               "20cm_2deg": {"error": {"x": 10.0, "y": 10.0, "z": 10.0, "roll": 1.0, "pitch": 1.0, "yaw": 0.5},
                             "baseline": {"x": 10.0, "y": 10.0, "z": 10.0, "roll": 1.0, "pitch": 1.0, "yaw": 1.0}}}
    folder = tmp_path / "models"
    for stage, validation in figures.items():
        _rewrite_validation(models / stage, folder / stage, validation)
    chain = _chain(folder)
    assert [list(m) for m in chain.axis_masks] == [[False, True, False, False, True, False],
                                                     [False, False, False, False, False, True]]
    assert chain.held_axes == ["x", "z", "roll"]
    path, _ = drive
    report = calibrate_drive(path, tmp_path / "report.json", chain, SETTINGS, DriveOptions(), CPU)
    proposed = report["quality"]["proposed_correction"]
    # per frame the held roll stays exactly 0 (Rz(yaw) @ Ry(pitch) has no roll); the SE(3) mean of the frames mixes
    # pitch and yaw only at second order (their product, under 0.1 degree here)
    for frame in report["frames"]["per_frame"]:
        assert abs(frame["correction"]["rotation_deg"][0]) < 1e-9
    assert abs(proposed["rotation_deg"][0]) < 0.1
    u = report["uncertainty"]
    assert u["held_axes"] == ["x", "z", "roll"]
    assert u["spread_translation_cm"][0] is None and u["spread_translation_cm"][2] is None
    assert u["spread_rotation_deg"][0] is None and u["spread_translation_cm"][1] is not None
    assert any("no model of the chain learned x, z, roll" in w for w in report["warnings"])
    assert [m["applied_axes"] for m in report["models"]] == [["y", "pitch"], ["yaw"]]


def test_a_chain_that_learned_nothing_returns_the_initial_guess_exactly(drive, models, tmp_path):
    chain = _chain(_rewrite_validation(models, tmp_path / "models", {}))
    assert chain.held_axes == list(AXES)
    path, _ = drive
    report = calibrate_drive(path, tmp_path / "report.json", chain, SETTINGS, DriveOptions(), CPU)
    np.testing.assert_array_equal(report["result"]["T_cam_lidar"], report["initial"]["T_cam_lidar"])
    assert report["quality"]["proposed_correction"]["translation_norm_cm"] < 1e-9


def test_a_model_file_without_validation_figures_is_refused(models, tmp_path):
    state = torch.load(next(models.rglob("model.pt")), weights_only=False)
    del state["validation"]
    torch.save(state, tmp_path / "old.pt")
    with pytest.raises(InputError, match=r"old\.pt: not a calibpipe model file of this version \(missing validation"):
        load_model(tmp_path / "old.pt", CPU)


def test_initial_file_overrides_tf_static(drive, models, tmp_path):
    path, truth = drive
    T = np.array(truth["T_cam_lidar"]["matrix"])
    (tmp_path / "initial.json").write_text(json.dumps({"T_cam_lidar": T.tolist()}))
    report = calibrate_drive(path, tmp_path / "r.json", _chain(models), SETTINGS,
                             DriveOptions(initial=tmp_path / "initial.json"), CPU)
    np.testing.assert_array_equal(report["initial"]["T_cam_lidar"], T)
    assert report["initial"]["source"].startswith("--initial")
    assert report["ros"]["parent_frame"] == truth["lidar_frame"]  # no tree to place it in: camera under the LiDAR


def test_intrinsics_file_replaces_a_missing_camera_info(drive, models, tmp_path):
    path, truth = drive
    no_info = _rewrite(path, tmp_path / "no_info.mcap", drop=("/pylon_camera_node/camera_info",))
    with pytest.raises(CalibrationError, match="no .*CameraInfo.* --intrinsics FILE"):
        calibrate_drive(no_info, tmp_path / "r.json", _chain(models), SETTINGS, DriveOptions(), CPU)
    assert not (tmp_path / "r.json").exists()
    reference = json.loads((Path(str(path).replace(".mcap", ".truth.json"))).read_text())
    with_info = calibrate_drive(path, tmp_path / "a.json", _chain(models), SETTINGS, DriveOptions(), CPU)
    camera = with_info["camera"]
    (tmp_path / "camera.yaml").write_text(json.dumps({"width": camera["width"], "height": camera["height"],
                                                      "K": camera["K"], "D": camera["D"]}))
    report = calibrate_drive(no_info, tmp_path / "b.json", _chain(models), SETTINGS,
                             DriveOptions(intrinsics=tmp_path / "camera.yaml"), CPU)
    assert report["camera"]["K"] == camera["K"] and reference["frames"] == SYNTH.drive_frames
    assert report["result"]["T_cam_lidar"] == with_info["result"]["T_cam_lidar"]


@pytest.mark.parametrize("settings, options, error, message", [
    (replace(SETTINGS, pair_tolerance_ms=0.5), DriveOptions(), CalibrationError,
     r"no scan on /velodyne_points has a camera frame .* within 0.5 ms \(header.stamp; the nearest is [0-9.]+ ms away\)"),
    (replace(SETTINGS, min_frames=50), DriveOptions(), CalibrationError,
     r"only 6 usable scan-image pairs, fewer than calibrate.min_frames = 50"),
    (replace(SETTINGS, min_points_in_view=10**7), DriveOptions(), CalibrationError, "6 with fewer than 10000000 points in view"),
    (SETTINGS, DriveOptions(lidar_topic="/os1_cloud_node/points"), DriveError, r"/os1_cloud_node/points.*/velodyne_points"),
])
def test_drives_that_cannot_be_calibrated_say_why(drive, models, tmp_path, settings, options, error, message):
    with pytest.raises(error, match=message):
        calibrate_drive(drive[0], tmp_path / "r.json", _chain(models), settings, options, CPU)
    assert not (tmp_path / "r.json").exists()


def test_tf_static_without_a_path_between_the_frames(drive, models, tmp_path):
    path, truth = drive
    from pipeline.io.mcap_writer import DriveWriter

    with DriveWriter(tmp_path / "tf.mcap") as w:
        w.write_tf_static([("base_link", "velodyne", np.eye(4)), ("map", truth["camera_frame"], np.eye(4))], 1, 1)
    tf_only = tmp_path / "tf.mcap"
    with open(tf_only, "rb") as f:
        tf_payload = next(m.data for _, c, m in make_reader(f).iter_messages() if c.topic == "/tf_static")
    broken = _rewrite(path, tmp_path / "broken_tf.mcap", edit=lambda topic, data: tf_payload if topic == "/tf_static" else data)
    with pytest.raises(TransformTreeError, match=rf"from 'velodyne' to '{truth['camera_frame']}'"):
        calibrate_drive(broken, tmp_path / "r.json", _chain(models), SETTINGS, DriveOptions(), CPU)


def test_images_that_do_not_decode_are_rejected_with_warnings(drive, models, tmp_path):
    path, _ = drive
    count = {"n": 0}

    def garble(topic, data):
        if topic.endswith("/compressed"):
            count["n"] += 1
            if count["n"] % 2 == 0:  # every second image: keep the CDR header and the JPEG's first bytes, zero the rest
                return data[:60] + bytes(len(data) - 60)
        return data

    garbled = _rewrite(path, tmp_path / "garbled.mcap", edit=garble)
    report = calibrate_drive(garbled, tmp_path / "r.json", _chain(models), SETTINGS, DriveOptions(), CPU)
    assert report["frames"]["rejected"]["images_not_decoded"] == 3 and report["frames"]["used"] == 3
    assert sum("does not decode" in w or "not decode" in w for w in report["warnings"]) == 3


def _poison_clouds(path: Path, dst: Path, every_point_of: set[int]) -> Path:
    """NaN and inf in every scan (the first 500 points NaN, the next 100 inf); scans in ``every_point_of`` all NaN."""
    from mcap_ros2.decoder import DecoderFactory

    from pipeline.io.pointcloud2 import dtype_from_fields

    decoders: dict = {}
    seen = {"n": -1}

    def poison(topic, data):
        if topic != "/velodyne_points":
            return data
        seen["n"] += 1
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            channel = next(c for c in summary.channels.values() if c.topic == topic)
            schema = summary.schemas[channel.schema_id]
        decode = decoders.setdefault(topic, DecoderFactory().decoder_for("cdr", schema))
        msg = decode(data)
        start = len(data) - 1 - len(msg.data)  # uint8[] data, then the one-byte is_dense
        assert data[start:start + len(msg.data)] == msg.data
        points = np.frombuffer(msg.data, dtype_from_fields(msg.fields, msg.point_step)).copy()
        if seen["n"] in every_point_of:
            points["x"] = np.nan
        else:
            points["x"][:500] = np.nan
            points["z"][500:600] = np.inf
        return data[:start] + points.tobytes() + data[start + len(msg.data):]

    return _rewrite(path, dst, edit=poison)


def test_non_finite_points_are_dropped_and_empty_scans_rejected(drive, models, tmp_path):
    path, _ = drive
    poisoned = _poison_clouds(path, tmp_path / "nan.mcap", every_point_of={1, 4})
    report = calibrate_drive(poisoned, tmp_path / "r.json", _chain(models), SETTINGS, DriveOptions(), CPU)
    assert report["frames"]["used"] == 4 and report["frames"]["rejected"]["too_few_points_in_view"] == 2
    assert [f["scan"] for f in report["frames"]["per_frame"]] == [0, 2, 3, 5]


def test_not_an_mcap_file(models, tmp_path):
    bad = tmp_path / "notes.mcap"
    bad.write_text("hello")
    with pytest.raises(InputError, match="not an MCAP file"):
        calibrate_drive(bad, tmp_path / "r.json", _chain(models), SETTINGS, DriveOptions(), CPU)


def test_expand_drives_and_report_paths(drive, tmp_path):
    path, _ = drive
    assert expand_drives([str(path.parent)]) == [path]
    assert expand_drives([str(path.parent / "*.mcap"), str(path)]) == [path]
    with pytest.raises(CalibrationError, match="no such drive file"):
        expand_drives([str(tmp_path / "missing.mcap")])
    assert report_paths([Path("a/x.mcap"), Path("b/x.mcap")], Path("out")) == [Path("out/x/report.json"),
                                                                            Path("out/x_2/report.json")]


def test_batch_with_two_jobs_keeps_going_past_a_failing_drive(drive, models, tmp_path):
    path, _ = drive
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + bytes(100))
    settings = replace(SETTINGS, jobs=2)
    files = sorted(models.rglob("model.pt"))
    summary = calibrate_batch([path, bad], tmp_path / "out", files, settings, DriveOptions())
    assert (summary["drives"], summary["succeeded"], summary["failed"]) == (2, 1, 1)
    ok, failed = summary["results"]
    assert ok["status"] == "ok" and (tmp_path / "out" / ok["report"]).is_file()
    assert failed["status"] == "failed" and str(bad) in failed["error"]
    on_disk = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert on_disk["failed"] == 1 and "tracebacks" not in on_disk


def test_cli_single_drive_and_batch(drive, models, tmp_path, capsys):
    path, _ = drive
    main(["-q", "--set", "calibrate.min_frames=3", "--set", "calibrate.min_points_in_view=50", "--set",
          "calibrate.threads=1", "calibrate", str(path), "--out", str(tmp_path / "one.json"), "--models", str(models)])
    assert (tmp_path / "one.json").is_file() and "report:" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_info:
        main(["-q", "calibrate", str(path), str(_rewrite(path, tmp_path / "copy.mcap")), "--out", str(tmp_path / "two.json"),
              "--models", str(models)])
    assert exit_info.value.code == 2
    assert capsys.readouterr().err == "error: 2 drives: use --out-dir DIR for one report per drive\n"
    with pytest.raises(SystemExit) as exit_info:
        main(["-q", "calibrate", str(path), "--out", str(tmp_path / "x.json"), "--models", str(tmp_path)])
    assert exit_info.value.code == 1
    assert capsys.readouterr().err.strip().startswith("error: --models") and not (tmp_path / "x.json").exists()
    with pytest.raises(SystemExit) as exit_info:
        main(["-q", "calibrate", str(path), "--out-dir", str(tmp_path / "many"), "--models", str(models),
              "--start-stage", "wide"])
    assert exit_info.value.code == 1 and not (tmp_path / "many").exists()
    assert capsys.readouterr().err == ("error: calibrate.start_stage: no model of the range 'wide' (the models are of: "
                                       "50cm_5deg, 20cm_2deg)\n")


def test_cli_without_trained_models_says_what_to_run(drive, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["-q", "--config", "tiny", "--workdir", str(tmp_path / "work"), "calibrate", str(drive[0]), "--out",
              str(tmp_path / "r.json")])
    assert exit_info.value.code == 1
    err = capsys.readouterr().err
    assert "is not trained for this config" in err and "calibpipe train --all-stages" in err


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
    report = calibrate_drive(cut, tmp_path / "r.json", _chain(models), SETTINGS, DriveOptions(), CPU)
    assert report["drive"]["truncated"] and "truncated" in " ".join(report["warnings"])
    assert SETTINGS.min_frames <= report["frames"]["used"] < SYNTH.drive_frames


def _as_foxglove(path: Path, dst: Path) -> Path:
    """The same drive re-recorded with Foxglove's protobuf schemas: the same points (x, y, z float32), JPEG bytes,
    intrinsics, static transforms, header stamps and log times."""
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
    from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
    from mcap_protobuf.writer import Writer as ProtobufWriter
    from mcap_ros2.decoder import DecoderFactory

    from pipeline.core.geometry import matrix_to_quaternion_xyzw
    from pipeline.io.pointcloud2 import cloud_to_array, xyz_float32
    from pipeline.io.ros2_schemas import ns_from_time_msg
    from pipeline.io.ros2_transforms import rigid_from_tf_message

    with open(path, "rb") as f_in, open(dst, "wb") as f_out, ProtobufWriter(f_out) as out:
        for _, channel, message, msg in make_reader(f_in, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                log_time_order=True):
            stamp = ns_from_time_msg(msg.header.stamp) if hasattr(msg, "header") else 0
            if channel.topic == "/tf_static":
                transforms = []
                for parent, child, T, t_ns in rigid_from_tf_message(msg):
                    ft = FrameTransform(parent_frame_id=parent, child_frame_id=child)
                    ft.translation.x, ft.translation.y, ft.translation.z = T[:3, 3]
                    ft.rotation.x, ft.rotation.y, ft.rotation.z, ft.rotation.w = matrix_to_quaternion_xyzw(T[:3, :3])
                    ft.timestamp.FromNanoseconds(t_ns)
                    transforms.append(ft)
                new = FrameTransforms(transforms=transforms)
            elif channel.topic.endswith("camera_info"):
                new = CameraCalibration(frame_id=msg.header.frame_id, width=msg.width, height=msg.height,
                                        distortion_model=msg.distortion_model, D=list(msg.d), K=list(msg.k))
                new.timestamp.FromNanoseconds(stamp)
            elif channel.topic.endswith("/compressed"):
                new = CompressedImage(frame_id=msg.header.frame_id, format=msg.format, data=msg.data)
                new.timestamp.FromNanoseconds(stamp)
            else:
                xyz = np.ascontiguousarray(xyz_float32(cloud_to_array(msg)))
                new = PointCloud(frame_id=msg.header.frame_id, point_stride=12, data=xyz.tobytes())
                for k, name in enumerate("xyz"):
                    new.fields.append(PackedElementField(name=name, offset=4 * k, type=PackedElementField.FLOAT32))
                new.timestamp.FromNanoseconds(stamp)
            out.write_message(channel.topic, new, log_time=message.log_time, publish_time=message.publish_time)
    return dst


def test_the_same_drive_in_the_foxglove_profile_gives_the_same_report(drive, models, tmp_path):
    path, _ = drive
    ros2 = calibrate_drive(path, tmp_path / "ros2.json", _chain(models), SETTINGS, DriveOptions(), CPU)
    fox = calibrate_drive(_as_foxglove(path, tmp_path / "foxglove.mcap"), tmp_path / "fox.json", _chain(models),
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
