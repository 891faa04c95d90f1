"""`calibpipe synth`: the RELLIS-3D layout and formats, the geometry both ways, determinism, the MCAP drives."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from pipeline.calibrate.label_agreement import label_agreement
from pipeline.config import SynthConfig, config_from_dict
from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import invert_transform
from pipeline.data.rellis3d import index_rellis3d
from pipeline.errors import ConfigError
from pipeline.io import rellis_files as rf
from pipeline.io.pointcloud2 import cloud_to_array
from pipeline.io.ros2_schemas import ns_from_time_msg
from pipeline.io.ros2_transforms import rigid_from_tf_message
from pipeline.synth.dataset import (
    COMPACT_AHEAD_M,
    FRAME_SPACING_M,
    plan_sequence,
    scene_params,
    sequence_splits,
    write_world,
)
from pipeline.synth.scene import SceneParams
from stages.synth import synth_key

TINY = SynthConfig(sequences=2, frames=4, drives=1, drive_frames=3, lidar="both", width=240, height=150)


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("synth")
    summary = write_world(out, TINY, jobs=2)
    return out, summary


def _truth(out: Path) -> dict:
    return json.loads((out / "truth.json").read_text())


def _camera(seq_dir: Path, width: int, height: int) -> PinholeCamera:
    fx, fy, cx, cy = rf.read_camera_info_txt(seq_dir / "camera_info.txt")
    return PinholeCamera.from_intrinsics(fx, fy, cx, cy, rf.RELLIS_DISTORTION, width, height)


def _label_agreement(
    seq_dir: Path, lidar: str, scan: int, image_name: str, T_cam_lidar: np.ndarray
) -> tuple[float, int]:
    """:func:`label_agreement` of one written scan and the label image of its camera frame."""
    points = rf.read_bin(seq_dir / f"{lidar}_cloud_node_kitti_bin" / rf.scan_file_name(scan))
    labels = rf.read_label(seq_dir / f"{lidar}_cloud_node_semantickitti_label_id" / rf.scan_file_name(scan, "label"))
    valid = np.linalg.norm(points[:, :3], axis=1) > 0
    label_image = cv2.imread(
        str(seq_dir / "pylon_camera_node_label_id" / image_name.replace(".jpg", ".png")), cv2.IMREAD_UNCHANGED
    )
    camera = _camera(seq_dir, label_image.shape[1], label_image.shape[0])
    return label_agreement(points[valid, :3], labels[valid], label_image, camera, T_cam_lidar)


def test_layout_counts_and_summary(world: tuple[Path, dict]) -> None:
    out, summary = world
    assert summary["sequences"] == 2 and summary["frames"] == 8 and summary["drives"] == 1
    root = out / "Rellis-3D"
    for seq in ("00000", "00001"):
        seq_dir = root / seq
        for name in ("camera_info.txt", "transforms.yaml", "vel2os1.yaml", "calib.txt", "poses.txt"):
            assert (seq_dir / name).is_file()
        images = sorted((seq_dir / "pylon_camera_node").glob("frame*.jpg"))
        scans = sorted((seq_dir / "os1_cloud_node_kitti_bin").glob("*.bin"))
        assert len(images) == 4 and len(scans) > len(images)  # the LiDAR starts first and frames drop
        assert len(list((seq_dir / "vel_cloud_node_kitti_bin").glob("*.bin"))) == len(scans)
        assert len(list((seq_dir / "os1_cloud_node_color_ply").glob("frame*.ply"))) == len(scans)
        assert len(rf.read_poses_txt(seq_dir / "poses.txt")) == len(scans)
        preview = cv2.imread(str(out / "previews" / f"{seq}.png"))
        assert preview.shape[0] == TINY.height and preview.shape[1] > 2 * TINY.width  # os1 and vel side by side
        np.testing.assert_allclose(rf.read_poses_txt(seq_dir / "poses.txt")[0], np.eye(4), atol=1e-9)


def test_files_parse_with_the_real_dataset_parsers_and_hold_what_was_meant(world: tuple[Path, dict]) -> None:
    out, _ = world
    truth = _truth(out)
    for seq in truth["sequences"]:
        seq_dir = out / "Rellis-3D" / seq["sequence"]
        K = np.array(seq["K"])
        assert rf.read_camera_info_txt(seq_dir / "camera_info.txt") == pytest.approx(
            (K[0, 0], K[1, 1], K[0, 2], K[1, 2])
        )
        np.testing.assert_allclose(
            invert_transform(rf.read_transforms_yaml(seq_dir / "transforms.yaml")), seq["T_cam_os1"], atol=1e-12
        )
        T_cam_vel = invert_transform(rf.read_transforms_yaml(seq_dir / "transforms.yaml")) @ rf.read_vel2os1_yaml(
            seq_dir / "vel2os1.yaml"
        )
        np.testing.assert_allclose(T_cam_vel, seq["T_cam_vel"], atol=1e-12)
        assert all(np.allclose(m, np.eye(4)[:3]) for m in rf.read_calib_txt(seq_dir / "calib.txt").values())
        os1 = rf.read_bin(seq_dir / "os1_cloud_node_kitti_bin" / "000000.bin")
        assert os1.shape == (131072, 4) and os1.dtype == np.float32
        no_return = np.all(os1[:, :3] == 0, axis=1)
        assert 0 < no_return.sum() < 131072  # organised, with all-zero no-return points
        assert 0 <= os1[:, 3].min() and os1[:, 3].max() <= 0.0125  # Ouster intensity scale
        ply = rf.read_ouster_ply(next((seq_dir / "os1_cloud_node_color_ply").glob("frame000000-*.ply")))
        np.testing.assert_array_equal(np.stack([ply["x"], ply["y"], ply["z"]], 1), os1[:, :3])
        assert np.array_equal(ply["ring"], np.arange(131072) % 64)  # column-major, ring 0 first
        vel = rf.read_bin(seq_dir / "vel_cloud_node_kitti_bin" / "000000.bin")
        assert not np.any(np.all(vel[:, :3] == 0, axis=1))  # Velodyne drops no-returns
        assert np.all(vel[:, 3] == np.round(vel[:, 3])) and vel[:, 3].max() <= 255  # raw integer steps
        image = cv2.imread(str(next((seq_dir / "pylon_camera_node").glob("*.jpg"))))
        assert image.shape == (TINY.height, TINY.width, 3)


def test_image_and_scan_counters_differ_and_pair_by_time(world: tuple[Path, dict]) -> None:
    out, _ = world
    for seq in _truth(out)["sequences"]:
        seq_dir = out / "Rellis-3D" / seq["sequence"]
        images = {
            rf.parse_stamped_name(p.name)[0]: rf.parse_stamped_name(p.name)[1]
            for p in (seq_dir / "pylon_camera_node").glob("*.jpg")
        }
        scans = {
            rf.parse_stamped_name(p.name)[0]: rf.parse_stamped_name(p.name)[1]
            for p in (seq_dir / "os1_cloud_node_color_ply").glob("*.ply")
        }
        pairs = seq["pairs"]
        assert any(image != scan for image, scan in pairs)
        for image, scan in pairs:
            assert 3 <= (images[image] - scans[scan]) / 1e6 <= 31  # ms, truncated to ms in the names
            nearest = min(scans, key=lambda s: abs(scans[s] - images[image]))
            assert nearest == scan


def test_split_lists_name_existing_paired_scans(world: tuple[Path, dict]) -> None:
    out, _ = world
    root = out / "Rellis-3D"
    listed = []
    for split in ("train", "val", "test"):
        pairs = rf.read_split_list(root / f"pt_{split}.lst")
        for scan_path, label_path in pairs:
            assert (root / scan_path).is_file() and (root / label_path).is_file()
            assert scan_path.split("/")[1] == "os1_cloud_node_kitti_bin"
        listed += [p for p, _ in pairs]
    assert len(listed) == len(set(listed)) == 8
    assert len(rf.read_split_list(root / "pt_train.lst")) > len(rf.read_split_list(root / "pt_test.lst"))


@pytest.mark.parametrize("lidar", ["os1", "vel"])
def test_geometry_both_ways_points_land_on_their_own_class(world: tuple[Path, dict], lidar: str) -> None:
    """The transforms.yaml written is the camera pose in the Ouster frame: inverted (as the note says the real file
    must be used) the points land on pixels of their own class; used as written they do not."""
    out, _ = world
    for seq in _truth(out)["sequences"]:
        seq_dir = out / "Rellis-3D" / seq["sequence"]
        T_os1_cam = rf.read_transforms_yaml(seq_dir / "transforms.yaml")
        T_os1_lidar = np.eye(4) if lidar == "os1" else rf.read_vel2os1_yaml(seq_dir / "vel2os1.yaml")
        image_index, scan = seq["pairs"][0]
        image_name = next((seq_dir / "pylon_camera_node").glob(f"frame{image_index:06d}-*.jpg")).name
        right, n_right = _label_agreement(seq_dir, lidar, scan, image_name, invert_transform(T_os1_cam) @ T_os1_lidar)
        wrong, _ = _label_agreement(seq_dir, lidar, scan, image_name, T_os1_cam @ T_os1_lidar)
        assert n_right > 100
        assert right > 0.9, right
        assert wrong < 0.6 * right


def _digest(out: Path) -> str:
    h = hashlib.sha256()
    for path in sorted(p for p in out.rglob("*") if p.is_file()):
        h.update(path.relative_to(out).as_posix().encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def test_same_seed_same_bytes_other_seed_other_world(tmp_path: Path) -> None:
    config = SynthConfig(sequences=1, frames=2, drives=1, drive_frames=2, lidar="vel", width=64, height=40)
    one, two, other = tmp_path / "one", tmp_path / "two", tmp_path / "other"
    write_world(one, config, jobs=1)
    write_world(two, config, jobs=2)
    write_world(other, SynthConfig(**{**config.__dict__, "seed": 1}), jobs=1)
    assert _digest(one) == _digest(two)
    assert _digest(one) != _digest(other)


def test_drive_opens_in_mcap_and_every_message_decodes(world: tuple[Path, dict]) -> None:
    out, _ = world
    truth = json.loads((out / "drives" / "drive_00.truth.json").read_text())
    counts: dict[str, int] = {}
    stamps: dict[str, list[int]] = {}
    transforms = []
    with open(out / "drives" / "drive_00.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/tf_static":
                transforms += rigid_from_tf_message(decoded)
                continue
            stamps.setdefault(channel.topic, []).append(ns_from_time_msg(decoded.header.stamp))
            assert message.log_time > ns_from_time_msg(decoded.header.stamp)
            if schema.name == "sensor_msgs/msg/PointCloud2":
                assert decoded.point_step == 22 and [f.name for f in decoded.fields] == [
                    "x",
                    "y",
                    "z",
                    "intensity",
                    "ring",
                    "time",
                ]
                assert len(cloud_to_array(decoded)) > 1000
            if schema.name == "sensor_msgs/msg/CompressedImage":
                image = cv2.imdecode(np.frombuffer(decoded.data, np.uint8), cv2.IMREAD_COLOR)
                assert image.shape == (TINY.height, TINY.width, 3)
            if schema.name == "sensor_msgs/msg/CameraInfo":
                assert decoded.distortion_model == "plumb_bob" and len(decoded.d) == 5
    assert counts == {
        "/tf_static": 1,
        truth["lidar_topic"]: 3,
        truth["image_topic"]: 3,
        "/pylon_camera_node/camera_info": 3,
    }
    offsets = np.array(stamps[truth["image_topic"]]) - np.array(stamps[truth["lidar_topic"]])
    assert np.all(np.abs(offsets / 1e6 - TINY.time_offset_ms) < 5 * TINY.time_jitter_ms)
    # the initial guess on /tf_static is the truth with the recorded miscalibration applied
    frames = {child: T for parent, child, T, _ in transforms}
    T_cam_lidar_initial = invert_transform(frames[truth["camera_frame"]]) @ frames[truth["lidar_frame"]]
    np.testing.assert_allclose(T_cam_lidar_initial, truth["T_cam_lidar_initial"]["matrix"], atol=1e-9)
    H = np.array(truth["miscalibration"]["H"])
    np.testing.assert_allclose(H @ np.array(truth["T_cam_lidar"]["matrix"]), T_cam_lidar_initial, atol=1e-9)
    assert np.all(np.abs(truth["miscalibration"]["rpy_deg"]) <= TINY.drive_miscalibration_deg)


def _calibpipe(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipeline", *args], cwd=cwd, capture_output=True, text=True, timeout=300
    )


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["synth", "--frames", "0"], 2, "error: Invalid value for '--frames'"),
        (["synth", "--lidar", "hdl64"], 2, "error: Invalid value for '--lidar'"),
        (["--set", "synth.frames=0", "synth"], 2,
         "error: synth.frames: expected an integer with 1 <= value <= 10000000, got 0"),
        (
            ["synth", "--out", "/proc/calibpipe-cannot-write-here"],
            1,
            "error: --out /proc/calibpipe-cannot-write-here: cannot write there",
        ),
    ],
)
def test_bad_arguments_give_one_line_errors(tmp_path: Path, args: list[str], code: int, message: str) -> None:
    result = _calibpipe(*args, cwd=tmp_path)
    assert result.returncode == code, result.stderr
    assert result.stderr.strip().splitlines() == [result.stderr.strip()]
    assert result.stderr.startswith(message), result.stderr


def test_out_refuses_a_non_empty_folder(tmp_path: Path) -> None:
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("mine")
    result = _calibpipe("synth", "--out", str(tmp_path / "full"), cwd=tmp_path)
    assert result.returncode == 1 and "exists and is not an empty folder" in result.stderr
    assert (tmp_path / "full" / "keep.txt").read_text() == "mine"


def test_synth_stage_through_the_cache(tmp_path: Path) -> None:
    small = ["--set", "synth.sequences=1", "--set", "synth.frames=2", "--set", "synth.drives=1", "--set",
             "synth.drive_frames=2", "--set", "synth.width=64", "--set", "synth.height=40", "--set", "synth.lidar=vel"]
    first = _calibpipe("--workdir", "work", *small, "synth", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    out = tmp_path / first.stdout.strip().split(": ", 1)[1]
    assert (out / "manifest.json").is_file() and (out / "Rellis-3D" / "pt_train.lst").is_file()
    second = _calibpipe("--workdir", "work", *small, "synth", cwd=tmp_path)
    assert "synth: cached" in second.stderr and "nothing to do" in second.stderr
    status = _calibpipe("--workdir", "work", *small[:-2], "--set", "synth.lidar=both", "status", cwd=tmp_path)
    assert status.stdout.split()[:3] == ["synth", "stale", "(synth.lidar)"]


def test_the_scene_spans_the_frames_asked_for() -> None:
    """Today's scene: 80 m plus 4.4 m per frame, 60 m margins. Compact: the lead scans, 4.4 m per frame and
    COMPACT_AHEAD_M, 30 m margins; the frames driven stay well inside it with the view ahead still filled."""
    assert scene_params(SynthConfig(frames=200)) == SceneParams(path_length_m=20.0 + 4.4 * 200 + 60.0)
    for frames in (3, 30):
        compact = SynthConfig(frames=frames, compact_sequences=True, near_objects=20.0)
        params = scene_params(compact)
        assert params.path_length_m == pytest.approx(10.0 + 4 * 3 + 4.4 * frames + COMPACT_AHEAD_M)
        assert (params.path_margin_m, params.n_near) == (30.0, 20.0)
        for seq in range(3):
            plan = plan_sequence(compact, seq)
            path = plan.scene.path
            stations = [float((s.T_world_os1[:2, 3] - path.origin) @ path.u) for s in plan.slots]
            assert 5.0 < stations[0] and stations[-1] + 70.0 < params.path_length_m + params.path_margin_m
            lead = next(i for i, s in enumerate(plan.slots) if s.image_index is not None)
            assert lead in (1, 2)  # scans before the first image
            assert stations[-1] - stations[0] < FRAME_SPACING_M * (len(plan.slots) + 2)


def test_split_by_sequence_counts() -> None:
    assert sequence_splits(3) == ["train", "val", "test"]
    assert Counter(sequence_splits(10)) == {"train": 6, "val": 2, "test": 2}
    assert Counter(sequence_splits(600)) == {"train": 420, "val": 90, "test": 90}
    assert sequence_splits(600) == sorted(sequence_splits(600), key=["train", "val", "test"].index)
    with pytest.raises(ConfigError, match=r"synth.split: sequences needs synth.sequences >= 3 .* got 2"):
        config_from_dict({"synth": {"split": "sequences", "sequences": 2}})


def test_new_options_join_the_key_only_when_set() -> None:
    key = synth_key(config_from_dict({}))
    assert not {"near_objects", "compact_sequences", "split"} & set(key)
    key = synth_key(config_from_dict({"synth": {"near_objects": 40, "compact_sequences": True, "split": "sequences"}}))
    assert (key["near_objects"], key["compact_sequences"], key["split"]) == (40.0, True, "sequences")


def test_a_velodyne_world_split_by_sequence_lists_whole_sequences_and_only_its_scans(tmp_path: Path) -> None:
    """Short compact sequences with near objects, the Velodyne alone, split by sequence: the lists give whole
    sequences to train/val/test and name only indices whose Velodyne scan was written. One sequence per worker or
    one scan per worker writes the same bytes."""
    config = SynthConfig(sequences=4, frames=1, drives=0, lidar="vel", width=64, height=40, near_objects=40.0,
                         compact_sequences=True, split="sequences")
    by_sequence, by_scan = tmp_path / "by_sequence", tmp_path / "by_scan"
    summary = write_world(by_sequence, config, jobs=1)  # 4 sequences >= 4 x 1 job: a sequence per task
    write_world(by_scan, config, jobs=2)  # 4 < 4 x 2 jobs: a scan per task
    assert _digest(by_sequence) == _digest(by_scan)
    assert summary["splits"] == {"train": 2, "val": 1, "test": 1}
    root = by_sequence / "Rellis-3D"
    assert not list(root.glob("*/os1_cloud_node_*"))
    members = {}
    for split in ("train", "val", "test"):
        for scan_path, label_path in rf.read_split_list(root / f"pt_{split}.lst"):
            seq, _, name = scan_path.split("/")
            assert (root / seq / "vel_cloud_node_kitti_bin" / name).is_file()
            assert (root / seq / "vel_cloud_node_semantickitti_label_id" / label_path.split("/")[2]).is_file()
            members.setdefault(split, set()).add(seq)
    assert members == {"train": {"00000", "00001"}, "val": {"00002"}, "test": {"00003"}}
    assert sum(len(seqs) for seqs in members.values()) == 4 and len(set().union(*members.values())) == 4


@pytest.mark.xfail(strict=True, reason="a Velodyne-only tree has no os1_cloud_node_color_ply names (the scan stamps), "
                   "so ingest pairs images and scans by index, which the synthetic counters do not share")
def test_a_velodyne_only_world_ingests_with_its_true_pairs(tmp_path: Path) -> None:
    config = SynthConfig(sequences=3, frames=2, drives=0, lidar="vel", width=64, height=40, compact_sequences=True,
                         split="sequences")
    write_world(tmp_path, config, jobs=1)
    index = index_rellis3d(tmp_path / "Rellis-3D", "vel", rf.RELLIS_DISTORTION)
    truth = {(seq["sequence"], scan) for seq in _truth(tmp_path)["sequences"] for _, scan in seq["pairs"]}
    assert {(f.sequence, int(f.scan_path.stem)) for f in index.frames} == truth
    assert index.split_source == "official lists" and not index.warnings
