"""Ingest: RELLIS-3D and KITTI readers, the Zarr store, resuming, fsspec URLs, and bad input."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import cv2
import fsspec
import numpy as np
import pytest
import zarr

from pipeline.config import SynthConfig
from pipeline.core.camera import PinholeCamera
from pipeline.core.lidar_beams import VLP32C_ELEVATIONS_DEG
from pipeline.data import store
from pipeline.data.frames import ring_from_elevation
from pipeline.data.ingest import write_store
from pipeline.data.kitti_odometry import index_kitti_odometry
from pipeline.data.rellis3d import index_rellis3d
from pipeline.data.store import frame_image, frame_image_bytes, frame_points, open_store
from pipeline.errors import InputError
from pipeline.io import rellis_files as rf
from pipeline.synth.dataset import write_world

SYNTH = SynthConfig(sequences=3, frames=5, drives=0, lidar="both", width=96, height=60)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("synth")
    write_world(out, SYNTH, jobs=2)
    return out


def _copy_tree(source: Path, dest: Path) -> Path:
    """A copy to break. The Ouster folders (three quarters of the tree's 220 MB) are hard links: the tests that copy
    read the Velodyne, and only remove Ouster folders, never write into their files."""

    def copy(src: str, dst: str) -> None:
        if Path(src).parent.name.startswith("os1_"):
            os.link(src, dst)
        else:
            shutil.copy2(src, dst)

    shutil.copytree(source, dest, copy_function=copy)
    return dest


@pytest.mark.parametrize("lidar", ["vel", "os1"])
def test_synthetic_tree_gives_the_right_splits_pairs_and_extrinsic(synthetic: Path, tmp_path: Path, lidar: str) -> None:
    truth = json.loads((synthetic / "truth.json").read_text())
    index = index_rellis3d(synthetic, lidar, rf.RELLIS_DISTORTION)
    assert index.pairing == "timestamp" and index.split_source == "official lists" and not index.warnings
    summary = write_store(tmp_path / "store.zarr", index, jobs=2, skip_errors=False)
    group = open_store(tmp_path / "store.zarr")
    assert summary["frames"] == 15 and summary["splits"] == truth["splits"]
    assert group.attrs["complete"] and group.attrs["lidar"] == lidar
    pairs = {(seq["sequence"], image, scan) for seq in truth["sequences"] for image, scan in seq["pairs"]}
    names = group["sequences/name"][:]
    stored = {
        (names[s], rf.parse_stamped_name(Path(img).name)[0], int(Path(scan).stem))
        for s, img, scan in zip(group["sequence"][:], group["source_image"][:], group["source_scan"][:])
    }
    assert stored == pairs
    for i, seq in enumerate(truth["sequences"]):
        assert names[i] == seq["sequence"]
        np.testing.assert_allclose(group["sequences/T_cam_lidar"][i], seq[f"T_cam_{lidar}"], atol=1e-12)
        np.testing.assert_allclose(group["sequences/K"][i], seq["K"], atol=1e-6)
    # frame 0: the points are the scan's returns and the image is the JPEG, as RGB
    points, ring = frame_points(group, 0)
    raw = rf.read_bin(synthetic / "Rellis-3D" / str(group["source_scan"][0]))
    np.testing.assert_array_equal(points, raw[np.any(raw[:, :3] != 0, axis=1)])
    expected_rings = 64 if lidar == "os1" else 32
    assert ring.min() == 0 and ring.max() == expected_rings - 1
    image = cv2.imread(str(synthetic / "Rellis-3D" / str(group["source_image"][0])))
    np.testing.assert_array_equal(frame_image(group, 0), image[:, :, ::-1])
    assert list(group["image_size"][0]) == [96, 60] and group.attrs["schema_version"] == 2


def test_ring_from_elevation_recovers_the_velodyne_beams(rng: np.random.Generator) -> None:
    from pipeline.synth.scene import generate_scene
    from pipeline.synth.sensors import LIDAR_MODELS, scan_lidar

    scene = generate_scene(rng)
    pose = scene.sample_vehicle_pose(rng, station=30.0)
    pose[2, 3] += 1.8
    scan = scan_lidar(scene, LIDAR_MODELS["vel"], pose, rng)
    assert LIDAR_MODELS["vel"].vertical_angles_deg == VLP32C_ELEVATIONS_DEG
    estimated = ring_from_elevation(scan.points[:, :3], VLP32C_ELEVATIONS_DEG)
    assert np.mean(estimated == scan.ring) > 0.999


def test_interrupted_ingest_resumes_from_the_frames_written(synthetic: Path, tmp_path: Path, caplog) -> None:
    tree = _copy_tree(synthetic, tmp_path / "tree")
    index = index_rellis3d(tree, "vel", rf.RELLIS_DISTORTION)
    late = index.frames[-1].scan_path
    good = late.read_bytes()
    late.write_bytes(good[:-3])  # the last frame is broken: the ingest stops there
    import pipeline.data.ingest as ingest_module

    ingest_module.BLOCK_FRAMES, saved = 4, ingest_module.BLOCK_FRAMES
    try:
        with pytest.raises(InputError, match=rf"{late.name}: size \d+ bytes is not a multiple of 16"):
            write_store(tmp_path / "store.zarr", index, jobs=1, skip_errors=False)
        group = open_store(tmp_path / "store.zarr")
        assert group.attrs["frames_written"] == 12 and not group.attrs["complete"]
        late.write_bytes(good)
        caplog.set_level("INFO", logger="calibpipe")
        summary = write_store(tmp_path / "store.zarr", index, jobs=1, skip_errors=False)
    finally:
        ingest_module.BLOCK_FRAMES = saved
    assert "resuming after 12 of 15 frames" in caplog.text
    fresh = tmp_path / "fresh.zarr"
    write_store(fresh, index, jobs=2, skip_errors=False)
    a, b = open_store(tmp_path / "store.zarr"), open_store(fresh)
    assert summary["frames"] == 15
    np.testing.assert_array_equal(a["offsets"][:], b["offsets"][:])
    np.testing.assert_array_equal(a["points"][:], b["points"][:])
    np.testing.assert_array_equal(a["image_offsets"][:], b["image_offsets"][:])
    np.testing.assert_array_equal(a["image_bytes"][:], b["image_bytes"][:])
    np.testing.assert_array_equal(a["image_size"][:], b["image_size"][:])


def test_skip_errors_lists_bad_frames_and_keeps_the_rest(synthetic: Path, tmp_path: Path) -> None:
    tree = _copy_tree(synthetic, tmp_path / "tree")
    index = index_rellis3d(tree, "vel", rf.RELLIS_DISTORTION)
    index.frames[2].image_path.write_bytes(b"not a jpeg")
    summary = write_store(tmp_path / "store.zarr", index, jobs=2, skip_errors=True)
    assert summary["frames"] == 14 and len(summary["skipped"]) == 1
    assert "not a decodable image" in summary["skipped"][0] and index.frames[2].image_path.name in summary["skipped"][0]
    group = open_store(tmp_path / "store.zarr")
    assert not group["valid"][2] and 2 not in np.concatenate(
        [group[f"splits/{s}"][:] for s in ("train", "val", "test")]
    )
    assert frame_image_bytes(group, 2).size == 0 and group["image_offsets"][2] == group["image_offsets"][3]
    with pytest.raises(InputError, match=r"frame 2 \(.*\) has no decodable image \(it was skipped at ingest\)"):
        frame_image(group, 2)
    for i in (1, 3):
        assert frame_image_bytes(group, i).tobytes() == index.frames[i].image_path.read_bytes()


def test_the_store_keeps_the_source_image_bytes_and_decodes_them_as_ingest_did(synthetic: Path, tmp_path: Path,
                                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    index = index_rellis3d(synthetic, "os1", rf.RELLIS_DISTORTION)
    import pipeline.data.ingest as ingest_module

    monkeypatch.setattr(store, "IMAGE_BYTES_CHUNK", 1000)  # files span chunks, blocks start mid-chunk
    ingest_module.BLOCK_FRAMES, saved = 4, ingest_module.BLOCK_FRAMES
    try:
        write_store(tmp_path / "store.zarr", index, jobs=2, skip_errors=False)
    finally:
        ingest_module.BLOCK_FRAMES = saved
    group = open_store(tmp_path / "store.zarr")
    sizes = [f.image_path.stat().st_size for f in index.frames]
    assert list(np.diff(group["image_offsets"][:])) == sizes and group["image_bytes"].shape == (sum(sizes),)
    assert group["image_bytes"].chunks == (1000,) and min(sizes) > 1000
    for i, frame in enumerate(index.frames):
        source = np.fromfile(frame.image_path, dtype=np.uint8)
        assert frame_image_bytes(group, i).tobytes() == source.tobytes()
        # what schema 1 stored as pixels (and so what precompute resizes): ingest's decode, BGR -> RGB
        old_pixels = cv2.cvtColor(cv2.imdecode(source, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        image = frame_image(group, i)
        assert image.dtype == np.uint8 and image.shape == (60, 96, 3)
        np.testing.assert_array_equal(image, old_pixels)
    assert group.attrs["image_decoder"].startswith(f"opencv {cv2.__version__}")


def test_real_rellis_jpeg_round_trips_byte_for_byte(realdata: Path, tmp_path: Path) -> None:
    tree = _real_rellis_tree(realdata, tmp_path / "tree")
    index = index_rellis3d(tree, "vel", rf.RELLIS_DISTORTION)
    write_store(tmp_path / "store.zarr", index, jobs=1, skip_errors=False)
    group = open_store(tmp_path / "store.zarr")
    source = index.frames[0].image_path.read_bytes()
    assert frame_image_bytes(group, 0).tobytes() == source and len(source) > store.IMAGE_BYTES_CHUNK  # spans chunks
    expected = cv2.cvtColor(cv2.imdecode(np.frombuffer(source, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(frame_image(group, 0), expected)
    assert expected.shape == (1200, 1920, 3) and list(group["image_size"][0]) == [1920, 1200]


@pytest.mark.parametrize("jobs", [1, 2])
@pytest.mark.parametrize("corrupt", [
    lambda data: b"not a jpeg",
    lambda data: data[: len(data) // 2],  # truncated
    lambda data: b"",
], ids=["garbage", "truncated", "empty"])
def test_an_image_that_does_not_decode_is_an_error_naming_the_file(synthetic: Path, tmp_path: Path, jobs: int,
                                                                  corrupt) -> None:
    tree = _copy_tree(synthetic, tmp_path / "tree")
    index = index_rellis3d(tree, "vel", rf.RELLIS_DISTORTION)
    bad = index.frames[6].image_path
    bad.write_bytes(corrupt(bad.read_bytes()))
    with pytest.raises(InputError, match=rf"^{re.escape(str(bad))}: not a decodable image \(expected JPEG or PNG\)$"):
        write_store(tmp_path / "store.zarr", index, jobs=jobs, skip_errors=False)
    assert not open_store(tmp_path / "store.zarr").attrs["complete"]


def test_a_missing_or_unreadable_image_is_an_error_naming_the_file(synthetic: Path, tmp_path: Path,
                                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    tree = _copy_tree(synthetic, tmp_path / "tree")
    index = index_rellis3d(tree, "vel", rf.RELLIS_DISTORTION)
    missing = index.frames[1].image_path
    missing.unlink()
    with pytest.raises(InputError, match=rf"^{re.escape(str(missing))}: image file is missing$"):
        write_store(tmp_path / "a.zarr", index, jobs=1, skip_errors=False)
    summary = write_store(tmp_path / "b.zarr", index, jobs=1, skip_errors=True)
    assert summary["frames"] == 14 and summary["skipped"] == [f"{missing}: image file is missing"]
    shutil.copy(index.frames[0].image_path, missing)
    unreadable = index.frames[4].image_path
    unreadable.chmod(0)
    if os.access(unreadable, os.R_OK):  # root reads a mode-000 file: make the read fail as it would for a user
        import pipeline.data.ingest as ingest_module

        fromfile = np.fromfile

        def denied(path, *args, **kwargs):
            if Path(path) == unreadable:
                raise PermissionError(13, "Permission denied", str(path))
            return fromfile(path, *args, **kwargs)

        monkeypatch.setattr(ingest_module.np, "fromfile", denied)
    try:
        message = rf"^{re.escape(str(unreadable))}: cannot read the image \(Permission denied\)$"
        with pytest.raises(InputError, match=message):
            write_store(tmp_path / "c.zarr", index, jobs=1, skip_errors=False)
    finally:
        unreadable.chmod(0o644)


@pytest.mark.parametrize("written", [7, 15])  # 15: every block was in, the crash came before the splits
def test_resume_drops_bytes_and_points_written_after_the_last_complete_block(synthetic: Path, tmp_path: Path,
                                                                           monkeypatch: pytest.MonkeyPatch,
                                                                           written: int) -> None:
    monkeypatch.setattr(store, "IMAGE_BYTES_CHUNK", 1000)  # the truncation point falls inside a chunk
    index = index_rellis3d(synthetic, "vel", rf.RELLIS_DISTORTION)
    fresh = tmp_path / "fresh.zarr"
    write_store(fresh, index, jobs=1, skip_errors=False)
    crashed = tmp_path / "crashed.zarr"
    shutil.copytree(fresh, crashed)
    group = open_store(crashed, mode="r+")
    # as if the ingest died after appending to the arrays, before recording frames_written (or the splits)
    group.attrs.update({"frames_written": written, "complete": False})
    for name in ("image_bytes", "points", "ring"):
        array = group[name]
        array.resize((array.shape[0] + 1000, *array.shape[1:]))
        array[-1000:] = 1
    summary = write_store(crashed, index, jobs=2, skip_errors=False)
    a, b = open_store(crashed), open_store(fresh)
    assert summary["frames"] == 15 and a.attrs["complete"]
    for name in ("image_bytes", "image_offsets", "image_size", "points", "ring", "offsets", "valid"):
        np.testing.assert_array_equal(a[name][:], b[name][:], err_msg=name)


def test_a_store_of_another_schema_is_refused_clearly_and_rewritten_by_ingest(synthetic: Path, tmp_path: Path) -> None:
    index = index_rellis3d(synthetic, "vel", rf.RELLIS_DISTORTION)
    path = tmp_path / "store.zarr"
    write_store(path, index, jobs=1, skip_errors=False)
    old = zarr.open_group(str(path), mode="r+")
    old.attrs["schema_version"] = 1  # as a store of calibpipe's ingest stage version 1 (decoded pixels in images/)
    old.create_array("images", shape=(15, 60, 96, 3), dtype="uint8")
    message = (
        rf"{re.escape(str(path))}: frame store schema 1, this calibpipe reads schema 2 \(re-run `calibpipe ingest`"
    )
    with pytest.raises(InputError, match=message):
        open_store(path)
    write_store(path, index, jobs=1, skip_errors=False)  # same frames, other schema: starts over, no resume
    group = open_store(path)
    assert group.attrs["schema_version"] == 2 and "images" not in group and group.attrs["complete"]
    np.testing.assert_array_equal(frame_image(group, 2), cv2.imread(str(index.frames[2].image_path))[:, :, ::-1])


def test_the_ingest_stage_version_changed_with_the_store_schema() -> None:
    from pipeline.config import config_from_dict
    from pipeline.errors import ConfigError
    from stages import ingest as ingest_stage

    # stage version 1 wrote schema 1; a cached version-1 entry must not be taken for a schema-2 store
    assert store.SCHEMA_VERSION == 2 and ingest_stage.VERSION >= 2
    # schema 1's zstd level of the image chunks is gone from the config, so an old config naming it is refused
    with pytest.raises(ConfigError, match="ingest.image_compression_level: unknown key"):
        config_from_dict({"ingest": {"image_compression_level": 1}})


def test_store_opens_from_an_fsspec_url(synthetic: Path, tmp_path: Path) -> None:
    index = index_rellis3d(synthetic, "vel", rf.RELLIS_DISTORTION)
    write_store(tmp_path / "store.zarr", index, jobs=1, skip_errors=False)
    fs = fsspec.filesystem("memory")
    fs.put(str(tmp_path / "store.zarr"), "/calibpipe-test/store.zarr", recursive=True)
    try:
        remote = open_store("memory://calibpipe-test/store.zarr")
        local = open_store(tmp_path / "store.zarr")
        np.testing.assert_array_equal(frame_points(remote, 3)[0], frame_points(local, 3)[0])
        np.testing.assert_array_equal(frame_image(remote, 3), frame_image(local, 3))
    finally:
        fs.rm("/calibpipe-test", recursive=True)


def _first_seq(tree: Path) -> Path:
    return tree / "Rellis-3D" / "00000"


@pytest.mark.parametrize(
    ("breakage", "message"),
    [
        (
            lambda seq: (seq / "transforms.yaml").write_text(
                "os1_cloud_node-pylon_camera_node:\n  t: {x: 1, y: 2, z: 3}\n"
            ),
            r"transforms\.yaml: .*q",
        ),
        (lambda seq: (seq / "transforms.yaml").write_text("{not yaml"), r"transforms\.yaml"),
        (lambda seq: (seq / "camera_info.txt").write_text("2813.6 2808.3 969.2\n"), r"camera_info\.txt"),
        (lambda seq: (seq / "camera_info.txt").unlink(), r"camera_info\.txt"),
        (
            lambda seq: (seq.parent / "pt_val.lst").write_text(
                "00000/os1_cloud_node_kitti_bin/999999.bin 00000/x/999999.label\n"
            ),
            r"pt_val\.lst: names 00000/os1_cloud_node_kitti_bin/999999\.bin, whose vel scan "
            r"00000/vel_cloud_node_kitti_bin/999999\.bin does not exist",
        ),
    ],
)
def test_bad_dataset_files_name_the_file(synthetic: Path, tmp_path: Path, breakage, message: str) -> None:
    tree = _copy_tree(synthetic, tmp_path / "tree")
    breakage(_first_seq(tree))
    with pytest.raises(InputError, match=message):
        index_rellis3d(tree, "vel", rf.RELLIS_DISTORTION)
    skipped = index_rellis3d(tree, "vel", rf.RELLIS_DISTORTION, skip_errors=True)
    assert len(skipped.skipped) == 1 and skipped.frames


def test_a_tree_with_the_velodyne_scans_alone_uses_the_official_lists(synthetic: Path, tmp_path: Path) -> None:
    """As ``synth --lidar vel`` writes it, or a user who downloaded one LiDAR: the lists name Ouster scans, which are
    not there; the Velodyne scans of the same indices are."""
    tree = _copy_tree(synthetic, tmp_path / "tree")
    removed = list(tree.glob("Rellis-3D/*/os1_cloud_node_kitti_bin"))
    for folder in removed:
        shutil.rmtree(folder)
    assert len(removed) == 3
    with_both = index_rellis3d(synthetic, "vel", rf.RELLIS_DISTORTION)
    alone = index_rellis3d(tree, "vel", rf.RELLIS_DISTORTION)
    assert alone.split_source == "official lists" and not alone.warnings
    assert [(f.sequence, f.scan_path.name, f.splits) for f in alone.frames] == [
        (f.sequence, f.scan_path.name, f.splits) for f in with_both.frames]
    with pytest.raises(InputError, match=r"os1_cloud_node_kitti_bin: no scans"):
        index_rellis3d(tree, "os1", rf.RELLIS_DISTORTION)


def test_empty_root_and_missing_sequences_are_clear_errors(tmp_path: Path, synthetic: Path) -> None:
    with pytest.raises(InputError, match="no RELLIS-3D sequences found"):
        index_rellis3d(tmp_path, "vel", rf.RELLIS_DISTORTION)
    with pytest.raises(InputError, match="does not exist"):
        index_rellis3d(tmp_path / "nowhere", "vel", rf.RELLIS_DISTORTION)
    with pytest.raises(InputError, match=r"dataset\.sequences: 00009 not found"):
        index_rellis3d(synthetic, "vel", rf.RELLIS_DISTORTION, sequences=("00009",))


def test_missing_split_lists_fall_back_to_a_seeded_split_by_sequence(synthetic: Path, tmp_path: Path) -> None:
    tree = _copy_tree(synthetic, tmp_path / "tree")
    for split in ("train", "val", "test"):
        (tree / "Rellis-3D" / f"pt_{split}.lst").unlink()
    index = index_rellis3d(tree, "vel", rf.RELLIS_DISTORTION, split_seed=3)
    assert index.split_source == "seeded by sequence (seed 3)"
    assert any("no pt_*.lst split lists" in w for w in index.warnings)
    by_split = {s: {f.sequence for f in index.frames if s in f.splits} for s in ("train", "val", "test")}
    assert all(len(v) == 1 for v in by_split.values()) and set.union(*by_split.values()) == {"00000", "00001", "00002"}


def test_without_scan_timestamps_pairs_by_index_and_warns(synthetic: Path, tmp_path: Path) -> None:
    tree = _copy_tree(synthetic, tmp_path / "tree")
    shutil.rmtree(_first_seq(tree) / "os1_cloud_node_color_ply")
    index = index_rellis3d(tree, "vel", rf.RELLIS_DISTORTION)
    assert index.pairing == "index" and any("paired by index" in w for w in index.warnings)


# ------------------------------------------------------------------------------------------- real data


def _real_rellis_tree(realdata: Path, dest: Path) -> Path:
    example = realdata / "rellis3d" / "utils" / "example"
    seq = dest / "Rellis-3D" / "00000"
    for folder, name, source in [
        ("pylon_camera_node", "frame000104-1581624663_149.jpg", "frame000104-1581624663_149.jpg"),
        ("os1_cloud_node_kitti_bin", "000104.bin", "000104.bin"),
        ("os1_cloud_node_color_ply", "frame000104-1581624663_170.ply", "frame000104-1581624663_170.ply"),
        ("vel_cloud_node_kitti_bin", "000104.bin", "vel000104.bin"),
    ]:
        (seq / folder).mkdir(parents=True, exist_ok=True)
        (seq / folder / name).symlink_to(example / source)
    for name in ("camera_info.txt", "transforms.yaml", "vel2os1.yaml"):
        (seq / name).symlink_to(example / name)
    return dest


@pytest.mark.parametrize(("lidar", "expected_inside"), [("os1", 7616), ("vel", 4879)])
def test_real_rellis_example_ingests_and_projects_into_the_image(realdata: Path, tmp_path: Path, lidar: str,
                                                                 expected_inside: int) -> None:
    tree = _real_rellis_tree(realdata, tmp_path / "tree")
    index = index_rellis3d(tree, lidar, rf.RELLIS_DISTORTION)
    assert len(index.frames) == 1 and index.pairing == "timestamp"
    assert index.frames[0].image_stamp_ns - index.frames[0].scan_stamp_ns == -21_000_000
    write_store(tmp_path / "store.zarr", index, jobs=1, skip_errors=False)
    group = open_store(tmp_path / "store.zarr")
    points, ring = frame_points(group, 0)
    camera = PinholeCamera(group["sequences/K"][0], group["sequences/D"][0], 1920, 1200)
    T = group["sequences/T_cam_lidar"][0]
    uv, z = camera.project(points[:, :3].astype(np.float64) @ T[:3, :3].T + T[:3, 3])
    assert abs(int(camera.in_view_mask(uv, z).sum()) - expected_inside) <= 0.01 * expected_inside
    assert len(points) == (77708 if lidar == "os1" else 37334)


def _kitti_calib_txt(object_calib: Path) -> str:
    """A KITTI object calib file as an odometry calib.txt: Tr maps velodyne into rectified camera 0."""
    values = {}
    for line in object_calib.read_text().splitlines():
        if ":" in line:
            key, numbers = line.split(":", 1)
            values[key] = np.array(numbers.split(), dtype=np.float64)
    R0 = np.eye(4)
    R0[:3, :3] = values["R0_rect"].reshape(3, 3)
    Tr = R0 @ np.vstack([values["Tr_velo_to_cam"].reshape(3, 4), [0, 0, 0, 1]])
    lines = [f"P{i}: " + " ".join(f"{v:.12e}" for v in values[f"P{i}"]) for i in range(4)]
    lines.append("Tr: " + " ".join(f"{v:.12e}" for v in Tr[:3].reshape(-1)))
    return "\n".join(lines) + "\n"


def _real_kitti_tree(realdata: Path, dest: Path) -> Path:
    """Frame 000000 as sequence 00, frames 000001-2 (another drive, another calibration) as sequence 01."""
    training = realdata / "kitti_object_vis" / "data" / "object" / "training"
    for seq_name, frames in (("00", (0,)), ("01", (1, 2))):
        seq = dest / "sequences" / seq_name
        (seq / "image_2").mkdir(parents=True)
        (seq / "velodyne").mkdir()
        for k, i in enumerate(frames):
            (seq / "image_2" / f"{k:06d}.png").symlink_to(training / "image_2" / f"{i:06d}.png")
            (seq / "velodyne" / f"{k:06d}.bin").symlink_to(training / "velodyne" / f"{i:06d}.bin")
        (seq / "calib.txt").write_text(_kitti_calib_txt(training / "calib" / f"{frames[0]:06d}.txt"))
    return dest


def test_real_kitti_frames_ingest_with_the_lccnet_split_and_project(realdata: Path, tmp_path: Path) -> None:
    tree = _real_kitti_tree(realdata, tmp_path / "kitti")
    index = index_kitti_odometry(tree)
    assert [f.splits for f in index.frames] == [("val", "test"), ("train",), ("train",)]
    write_store(tmp_path / "store.zarr", index, jobs=1, skip_errors=False)
    group = open_store(tmp_path / "store.zarr")
    assert list(group["image_size"][:, 0]) == [1224, 1242, 1242] and list(group["image_size"][:, 1]) == [370, 375, 375]
    for i, frame in enumerate(index.frames):  # PNG: the file's bytes, and a lossless decode of them
        assert frame_image_bytes(group, i).tobytes() == frame.image_path.read_bytes()
        np.testing.assert_array_equal(frame_image(group, i), cv2.imread(str(frame.image_path))[:, :, ::-1])
    assert list(group["splits/val"][:]) == [0] and list(group["splits/train"][:]) == [1, 2]
    inside = []
    for i in range(3):
        points, ring = frame_points(group, i)
        assert ring.min() == -1
        width, height = group["image_size"][i]
        s = int(group["sequence"][i])
        camera = PinholeCamera(group["sequences/K"][s], np.zeros(5), int(width), int(height))
        T = group["sequences/T_cam_lidar"][s]
        uv, z = camera.project(points[:, :3].astype(np.float64) @ T[:3, :3].T + T[:3, 3])
        inside.append(int(camera.in_view_mask(uv, z).sum()))
    # the note's counts use the full P2 @ R0_rect @ Tr; pykitti's T2 keeps only P2's x baseline term
    for count, expected in zip(inside, (20285, 18630, 20210)):
        assert abs(count - expected) <= 0.01 * expected, inside


# ---------------------------------------------------------------------------------------------- damaged stores
def flip_positions(size: int) -> list[int]:
    """Bytes of a chunk file to flip: the first 24 (the zstd frame header and the first block's header), the last 4
    (zstd's content checksum, or the crc32c of an uncompressed chunk) and 40 spread over the rest."""
    spread = np.linspace(24, size - 5, 40).astype(int).tolist()
    return sorted({*range(min(24, size)), *spread, *range(size - 4, size)})


def one_line_corrupt_error(error: BaseException, chunk_file: Path, stage: str) -> str:
    """The message of a damaged-chunk error, checked: one line naming the chunk file and the stage to force."""
    message = str(error)
    assert "\n" not in message, message
    assert str(chunk_file) in message and f"`calibpipe {stage} --force`" in message, message
    return message


def _write_small_store(synthetic: Path, path: Path) -> Path:
    write_store(path, index_rellis3d(synthetic, "vel", rf.RELLIS_DISTORTION), jobs=1, skip_errors=False)
    return path


@pytest.mark.parametrize(("array", "chunk", "read"), [
    ("points", ("c", "0", "0"), lambda group: frame_points(group, 0)),
    ("ring", ("c", "0"), lambda group: frame_points(group, 0)),
    ("image_bytes", ("c", "0"), lambda group: frame_image_bytes(group, 0)),
])
def test_every_flipped_byte_of_a_chunk_is_an_error_naming_the_chunk(synthetic: Path, tmp_path: Path, array: str,
                                                                    chunk: tuple[str, ...], read) -> None:
    """Without checksums most single-byte flips of a points chunk decoded to other points, silently; with zstd's
    content checksum (and crc32c for the uncompressed image bytes) every flip is the one-line error."""
    path = _write_small_store(synthetic, tmp_path / "store.zarr")
    chunk_file = path / array / Path(*chunk)
    good = chunk_file.read_bytes()
    group = open_store(path)
    silent, internal = [], []
    for position in flip_positions(len(good)):
        damaged = bytearray(good)
        damaged[position] ^= 0xFF
        chunk_file.write_bytes(bytes(damaged))
        try:
            read(group)
        except InputError as exc:
            message = one_line_corrupt_error(exc, chunk_file, "ingest")
            assert f"{array} of frame 0" in message, message
        except Exception as exc:  # noqa: BLE001 - an internal error is a failure of this test, reported below
            internal.append(f"{position}: {type(exc).__name__}")
        else:
            silent.append(position)
    assert not silent and not internal, (f"{chunk_file}: flipped bytes read without an error at {silent}, "
                                         f"with an internal error at {internal}")


@pytest.mark.parametrize("keep", [0, 3, 1000, -1])  # bytes of the chunk file left: none, a few, part, all but one
def test_a_truncated_chunk_is_the_one_line_error(synthetic: Path, tmp_path: Path, keep: int) -> None:
    path = _write_small_store(synthetic, tmp_path / "store.zarr")
    group = open_store(path)
    for chunk_file, read in ((path / "points" / "c" / "0" / "0", lambda: frame_points(group, 0)),
                             (path / "image_bytes" / "c" / "0", lambda: frame_image(group, 0))):
        good = chunk_file.read_bytes()
        chunk_file.write_bytes(good[:keep])
        with pytest.raises(InputError) as excinfo:
            read()
        one_line_corrupt_error(excinfo.value, chunk_file, "ingest")
        chunk_file.write_bytes(good)


def test_a_frame_across_two_chunks_names_the_damaged_one(synthetic: Path, tmp_path: Path) -> None:
    path = _write_small_store(synthetic, tmp_path / "store.zarr")
    group = open_store(path)
    offsets = group["offsets"][:]
    frame = int(np.flatnonzero((offsets[:-1] < store.POINTS_CHUNK) & (offsets[1:] > store.POINTS_CHUNK))[0])
    chunk_file = path / "points" / "c" / "1" / "0"
    chunk_file.write_bytes(chunk_file.read_bytes()[:-10])
    with pytest.raises(InputError, match=rf"points of frame {frame}\b") as excinfo:
        frame_points(group, frame)
    message = one_line_corrupt_error(excinfo.value, chunk_file, "ingest")
    assert str(path / "points" / "c" / "0" / "0") not in message


def _arrays_without_checksum(group: zarr.Group) -> list[str]:
    """Arrays of a group whose chunks carry no checksum (neither zstd's content checksum nor a crc32c)."""
    from zarr.codecs import Crc32cCodec, ZstdCodec

    def checked(codec) -> bool:
        return isinstance(codec, Crc32cCodec) or (isinstance(codec, ZstdCodec) and codec.checksum)

    return sorted(name for name, array in group.arrays() if not any(checked(c) for c in array.metadata.codecs)) + [
        f"{name}/{inner}" for name, sub in group.groups() for inner in _arrays_without_checksum(sub)]


def test_every_array_of_the_store_carries_a_checksum(synthetic: Path, tmp_path: Path) -> None:
    from stages import ingest as ingest_stage

    path = _write_small_store(synthetic, tmp_path / "store.zarr")
    assert _arrays_without_checksum(open_store(path)) == []
    assert ingest_stage.VERSION >= 3  # version 2 wrote chunks without checksums: those stores are rebuilt once


def test_a_deleted_store_with_its_manifest_kept_is_missing_and_rebuilt(tmp_path: Path) -> None:
    import subprocess
    import sys

    overrides = ["synth.sequences=1", "synth.split=frames", "synth.frames=6", "synth.drives=0", "synth.width=96",
                 "synth.height=60"]
    small = [arg for override in overrides for arg in ("--set", override)]

    def calibpipe(*args: str) -> subprocess.CompletedProcess:
        command = [sys.executable, "-m", "pipeline", "--config", "tiny", "--workdir", "work", *small, *args]
        result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stderr
        return result

    def states() -> dict[str, str]:
        return {line.split()[0]: line.split(maxsplit=1)[1] for line in calibpipe("status").stdout.splitlines()}

    calibpipe("ingest")
    assert states()["ingest"].startswith("cached")
    (entry,) = [p for p in (tmp_path / "work" / "ingest").iterdir() if p.is_dir()]
    shutil.rmtree(entry / "store.zarr")
    assert (entry / "manifest.json").is_file()
    assert states()["ingest"].startswith("missing") and states()["synth"].startswith("cached")
    again = calibpipe("ingest")
    assert "ingest: running (missing" in again.stderr and "synth: cached" in again.stderr
    assert open_store(entry / "store.zarr").attrs["complete"]
    assert states()["ingest"].startswith("cached")
