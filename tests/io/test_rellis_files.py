"""Tests for pipeline.io.rellis_files: exact round trips, malformed input, and the real RELLIS-3D example frame."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import euler_xyz_to_matrix, invert_transform, make_transform, transform_points
from pipeline.io import rellis_files as rf
from pipeline.io.rellis_files import FormatError

RELLIS_D = [-0.134313, -0.025905, 0.002181, 0.00084, 0.0]
EXAMPLE = Path("rellis3d/utils/example")


def random_rigid(rng: np.random.Generator) -> np.ndarray:
    return make_transform(euler_xyz_to_matrix(*rng.uniform(-np.pi, np.pi, 3)), rng.normal(0, 2, 3))


# ---------------------------------------------------------------------------------------------------- round trips
def test_bin_round_trip(tmp_path, rng):
    pts = rng.normal(0, 20, (1000, 4)).astype(np.float32)
    pts[::7] = 0.0
    rf.write_bin(tmp_path / "000001.bin", pts)
    assert (tmp_path / "000001.bin").stat().st_size == 16000
    back = rf.read_bin(tmp_path / "000001.bin")
    assert back.dtype == np.float32 and back.shape == (1000, 4)
    np.testing.assert_array_equal(back, pts)
    rf.write_bin(tmp_path / "empty.bin", np.zeros((0, 4)))
    assert rf.read_bin(tmp_path / "empty.bin").shape == (0, 4)
    with pytest.raises(ValueError, match=r"\(N, 4\)"):
        rf.write_bin(tmp_path / "x.bin", pts[:, :3])


def test_label_round_trip(tmp_path, rng):
    lab = (rng.integers(0, 35, 500) | (rng.integers(0, 5, 500) << 16)).astype(np.uint32)
    rf.write_label(tmp_path / "a.label", lab)
    back = rf.read_label(tmp_path / "a.label")
    assert back.dtype == np.uint32
    np.testing.assert_array_equal(back, lab)
    (tmp_path / "b.label").write_bytes(b"\0" * 6)
    with pytest.raises(FormatError, match="multiple of 4"):
        rf.read_label(tmp_path / "b.label")


def test_camera_info_round_trip(tmp_path, rng):
    p = tmp_path / "camera_info.txt"
    rf.write_camera_info_txt(p, 2813.643275, 2808.326079, 969.285772, 624.049972)
    assert p.read_text() == "2813.643275 2808.326079 969.285772 624.049972\n"  # the real file's bytes
    vals = tuple(float(v) for v in rng.uniform(1, 3000, 4))
    rf.write_camera_info_txt(p, *vals)
    assert rf.read_camera_info_txt(p) == vals


def test_transforms_yaml_round_trip(tmp_path, rng):
    p = tmp_path / "transforms.yaml"
    for _ in range(20):
        T = random_rigid(rng)
        rf.write_transforms_yaml(p, T)
        np.testing.assert_allclose(rf.read_transforms_yaml(p), T, rtol=0, atol=1e-12)
    T = make_transform(euler_xyz_to_matrix(1e-7, 0, 0), [1e-05, -3e-20, 1e17])  # exponent floats stay floats
    rf.write_transforms_yaml(p, T)
    doc = yaml.safe_load(p.read_text())
    values = list(doc[rf.TRANSFORMS_KEY]["q"].values()) + list(doc[rf.TRANSFORMS_KEY]["t"].values())
    assert all(isinstance(v, float) for v in values), values
    np.testing.assert_allclose(rf.read_transforms_yaml(p), T, rtol=1e-15, atol=1e-12)
    rf.write_vel2os1_yaml(tmp_path / "vel2os1.yaml", T)
    assert (tmp_path / "vel2os1.yaml").read_text().startswith("vel2os1:\n  q:\n    w: ")
    np.testing.assert_allclose(rf.read_vel2os1_yaml(tmp_path / "vel2os1.yaml"), T, rtol=1e-15, atol=1e-12)
    with pytest.raises(ValueError, match="rigid"):
        rf.write_transforms_yaml(p, np.diag([2.0, 1, 1, 1]))


def test_transforms_yaml_textual_style(tmp_path, rng):
    rf.write_transforms_yaml(tmp_path / "t.yaml", random_rigid(rng))
    skeleton = re.sub(r": -?[0-9][0-9.e+-]*\n", ": N\n", (tmp_path / "t.yaml").read_text())
    assert skeleton == (
        "os1_cloud_node-pylon_camera_node:\n  q:\n    w: N\n    x: N\n    y: N\n    z: N\n"
        "  t:\n    x: N\n    y: N\n    z: N\n"
    )


def test_calib_and_poses_round_trip(tmp_path, rng):
    rf.write_calib_txt(tmp_path / "calib.txt")
    calib = rf.read_calib_txt(tmp_path / "calib.txt")
    assert list(calib) == ["P0", "P1", "P2", "P3", "Tr"]
    for M in calib.values():
        np.testing.assert_array_equal(M, np.eye(3, 4))
    custom = {"P2": rng.normal(size=(3, 4)), "Tr": rng.normal(size=(3, 4))}
    rf.write_calib_txt(tmp_path / "c2.txt", custom)
    back = rf.read_calib_txt(tmp_path / "c2.txt")
    for k in custom:
        np.testing.assert_array_equal(back[k], custom[k])
    poses = np.stack([random_rigid(rng) for _ in range(30)])
    rf.write_poses_txt(tmp_path / "poses.txt", poses)
    assert len((tmp_path / "poses.txt").read_text().splitlines()) == 30
    np.testing.assert_array_equal(rf.read_poses_txt(tmp_path / "poses.txt"), poses)
    rf.write_poses_txt(tmp_path / "empty.txt", np.zeros((0, 4, 4)))
    assert rf.read_poses_txt(tmp_path / "empty.txt").shape == (0, 4, 4)


def test_split_list_round_trip(tmp_path):
    pairs = [
        ("00000/os1_cloud_node_kitti_bin/000104.bin", "00000/os1_cloud_node_semantickitti_label_id/000104.label"),
        ("00000/pylon_camera_node/frame000104-1581624663_149.jpg",
         "00000/pylon_camera_node_label_id/frame000104-1581624663_149.png"),
    ]
    rf.write_split_list(tmp_path / "pt_train.lst", pairs)
    assert rf.read_split_list(tmp_path / "pt_train.lst") == pairs
    (tmp_path / "messy.lst").write_text("  a.bin\tb.label  \n\n c.bin   d.label\n")
    assert rf.read_split_list(tmp_path / "messy.lst") == [("a.bin", "b.label"), ("c.bin", "d.label")]
    with pytest.raises(ValueError, match="whitespace"):
        rf.write_split_list(tmp_path / "bad.lst", [("a b.bin", "c.label")])


def test_file_names():
    stamp = 1581624663 * 10**9 + 149_999_999  # .149999999 s must truncate to 149, never round to 150
    assert rf.image_file_name(104, stamp) == "frame000104-1581624663_149.jpg"
    assert rf.image_file_name(104, stamp, ext="png") == "frame000104-1581624663_149.png"
    assert rf.ply_file_name(104, 1581624663 * 10**9 + 170_000_000) == "frame000104-1581624663_170.ply"
    assert rf.image_file_name(3, 1581624663 * 10**9 + 7_000_000) == "frame000003-1581624663_007.jpg"
    assert rf.scan_file_name(104) == "000104.bin"
    assert rf.scan_file_name(104, ext="label") == "000104.label"
    assert rf.parse_stamped_name("frame000104-1581624663_149.jpg") == (104, 1581624663_149_000_000)
    assert rf.parse_stamped_name("/a/b/frame000104-1581624663_170.ply") == (104, 1581624663_170_000_000)
    assert rf.parse_stamped_name("frame1234567-5_007.png") == (1234567, 5_007_000_000)
    idx, ns = rf.parse_stamped_name(rf.image_file_name(42, stamp))
    assert (idx, ns) == (42, stamp - 999_999)
    for bad in ["frame104-1581624663_149.jpg", "frame000104-1581624663_1499.jpg", "frame000104_1581624663_149.jpg",
                "000104.bin", "frame000104-1581624663.149.jpg", "frame000104-1581624663_149"]:
        with pytest.raises(FormatError, match="does not match"):
            rf.parse_stamped_name(bad)
    with pytest.raises(TypeError):
        rf.image_file_name(1, 1.5816246631e18)  # float ns stamps are refused


def test_ouster_ply_round_trip(tmp_path, rng):
    n = 640
    xyz = rng.normal(0, 10, (n, 3)).astype(np.float32)
    intensity = rng.integers(0, 800, n).astype(np.float32)
    ring = (np.arange(n) % 64).astype(np.uint8)
    t_ns = (np.arange(n) // 64 * 48_828).astype(np.uint32)
    range_mm = rng.integers(0, 120_000, n).astype(np.uint32)
    refl = rng.integers(0, 65535, n).astype(np.uint16)
    p = tmp_path / rf.ply_file_name(7, 1581624663_170_000_000)
    rf.write_ouster_ply(p, xyz, intensity, ring, t_ns, range_mm, reflectivity=refl)
    assert p.stat().st_size == 252 + 29 * n - len("131072") + len(str(n))
    back = rf.read_ouster_ply(p)
    assert list(back) == ["x", "y", "z", "intensity", "t", "reflectivity", "ring", "noise", "range"]
    np.testing.assert_array_equal(np.stack([back["x"], back["y"], back["z"]], 1), xyz)
    for name, want in [("intensity", intensity), ("ring", ring), ("t", t_ns), ("range", range_mm),
                       ("reflectivity", refl), ("noise", np.zeros(n))]:
        np.testing.assert_array_equal(back[name], want)
    assert back["ring"].dtype == np.uint8 and back["t"].dtype == np.uint32
    with pytest.raises(ValueError, match="ring"):
        rf.write_ouster_ply(p, xyz, intensity, ring.astype(int) + 250, t_ns, range_mm)


# ---------------------------------------------------------------------------------------------------- bad input
def test_bad_bin(tmp_path):
    p = tmp_path / "000001.bin"
    p.write_bytes(b"\0" * 1234)
    with pytest.raises(FormatError) as info:
        rf.read_bin(p)
    msg = str(info.value)
    assert str(p) in msg and "multiple of 16" in msg and "1234" in msg and "\n" not in msg
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize(
    "text,key_in_msg",
    [
        ("os1_cloud_node-pylon_camera_node:\n  t: {x: 0, y: 0, z: 0}\n", "os1_cloud_node-pylon_camera_node.q"),
        ("os1_cloud_node-pylon_camera_node:\n  q: {w: 1, x: 0, y: 0, z: 0}\n", "os1_cloud_node-pylon_camera_node.t"),
        ("os1_cloud_node-pylon_camera_node:\n  q: {w: one, x: 0, y: 0, z: 0}\n  t: {x: 0, y: 0, z: 0}\n",
         "os1_cloud_node-pylon_camera_node.q.w"),
        ("os1_cloud_node-pylon_camera_node:\n  q: {w: 1, x: 0, y: 0}\n  t: {x: 0, y: 0, z: 0}\n",
         "os1_cloud_node-pylon_camera_node.q.z"),
        ("os1_cloud_node-pylon_camera_node:\n  q: {w: 1, x: 0, y: 0, z: 0}\n  t: {x: 0, y: [1], z: 0}\n",
         "os1_cloud_node-pylon_camera_node.t.y"),
        ("os1_cloud_node-pylon_camera_node:\n  q: {w: 0, x: 0, y: 0, z: 0}\n  t: {x: 0, y: 0, z: 0}\n",
         "zero quaternion"),
        ("os1_cloud_node-pylon_camera_node:\n  q: {w: .nan, x: 0, y: 0, z: 0}\n  t: {x: 0, y: 0, z: 0}\n",
         "os1_cloud_node-pylon_camera_node.q.w"),
        ("vel2os1:\n  q: {w: 1, x: 0, y: 0, z: 0}\n  t: {x: 0, y: 0, z: 0}\n", "os1_cloud_node-pylon_camera_node"),
        ("os1_cloud_node-pylon_camera_node: [1, 2]\n", "os1_cloud_node-pylon_camera_node"),
        ("q: {w: 1, x: 0\n  t: [unclosed\n", "not valid YAML"),
        ("just a string\n", "os1_cloud_node-pylon_camera_node"),
        ("", "os1_cloud_node-pylon_camera_node"),
    ],
)
def test_bad_transforms_yaml(tmp_path, text, key_in_msg):
    p = tmp_path / "transforms.yaml"
    p.write_text(text)
    with pytest.raises(FormatError) as info:
        rf.read_transforms_yaml(p)
    msg = str(info.value)
    assert msg.startswith(f"{p}: ") and key_in_msg in msg and "\n" not in msg, msg


def test_yaml_numbers_written_as_strings_are_accepted(tmp_path):
    # PyYAML (YAML 1.1) reads 1e-05 (no dot) as a string; a hand-written file may contain it
    p = tmp_path / "vel2os1.yaml"
    p.write_text("vel2os1:\n  q: {w: 1, x: 0, y: 0, z: 0}\n  t: {x: 1e-05, y: 0, z: -2}\n")
    np.testing.assert_array_equal(rf.read_vel2os1_yaml(p)[:3, 3], [1e-05, 0, -2])


@pytest.mark.parametrize(
    "text,expect",
    [("2813.6 2808.3 969.3\n", "4 numbers"), ("fx fy cx cy\n", "'fx' is not a number"),
     ("1 2 3 4 5\n", "found 5"), ("", "found 0"), ("0 2808 969 624\n", "positive"), ("1 2 nan 4", "finite")],
)
def test_bad_camera_info(tmp_path, text, expect):
    p = tmp_path / "camera_info.txt"
    p.write_text(text)
    with pytest.raises(FormatError, match=re.escape(expect)) as info:
        rf.read_camera_info_txt(p)
    assert str(p) in str(info.value)


def test_bad_text_files(tmp_path):
    (tmp_path / "calib.txt").write_text("P0: 1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(FormatError, match=r"line 1 \(P0\): expected 12 numbers"):
        rf.read_calib_txt(tmp_path / "calib.txt")
    (tmp_path / "calib2.txt").write_text("P0 1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(FormatError, match="NAME: 12 numbers"):
        rf.read_calib_txt(tmp_path / "calib2.txt")
    (tmp_path / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n1 0 0 0 0 1 0 0 0 0 1 x\n")
    with pytest.raises(FormatError, match="line 2"):
        rf.read_poses_txt(tmp_path / "poses.txt")
    (tmp_path / "a.lst").write_text("a.bin b.label\nc.bin\n")
    with pytest.raises(FormatError, match="line 2: expected 2"):
        rf.read_split_list(tmp_path / "a.lst")
    (tmp_path / "bin.txt").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(FormatError, match="UTF-8"):
        rf.read_camera_info_txt(tmp_path / "bin.txt")


def test_bad_ply(tmp_path, rng):
    p = tmp_path / "a.ply"
    n = 10
    z = np.zeros(n)
    rf.write_ouster_ply(p, np.zeros((n, 3), np.float32), z, z.astype(np.uint8), z, z)
    good = p.read_bytes()
    p.write_bytes(good[:-5])
    with pytest.raises(FormatError, match="10 vertices x 29 bytes"):
        rf.read_ouster_ply(p)
    p.write_bytes(good.replace(b"property uint range\n", b"property float range\n"))
    with pytest.raises(FormatError, match="header differs"):
        rf.read_ouster_ply(p)
    p.write_bytes(good.replace(b"binary_little_endian", b"ascii"))
    with pytest.raises(FormatError, match="binary_little_endian"):
        rf.read_ouster_ply(p)


# ---------------------------------------------------------------------------------------------------- real data
def test_real_files(realdata):
    ex = realdata / EXAMPLE
    os1 = rf.read_bin(ex / "000104.bin")
    assert os1.shape == (131_072, 4) and os1.dtype == np.float32
    no_return = ~os1[:, :3].any(axis=1)
    assert int(no_return.sum()) == 53_364
    # "all-zero" holds for x, y, z only: 46,098 of the no-return rows still carry a non-zero intensity
    assert int((no_return & (os1[:, 3] > 0)).sum()) == 46_098
    vel = rf.read_bin(ex / "vel000104.bin")
    assert vel.shape == (37_334, 4) and not (~vel[:, :3].any(axis=1)).any()
    assert vel[:, 3].max() == 235 and np.array_equal(vel[:, 3], np.round(vel[:, 3]))  # raw, not normalised
    assert os1[:, 3].max() < 0.012
    lab = rf.read_label(ex / "000104.label")
    assert lab.shape == (131_072,) and not (lab >> 16).any()
    assert set(np.unique(lab & 0xFFFF)) == {0, 3, 4, 17, 18, 19, 23, 31, 33}
    assert rf.read_camera_info_txt(ex / "camera_info.txt") == (2813.643275, 2808.326079, 969.285772, 624.049972)
    # v1.1: the file's quaternion (w<0) and translation, returned as written (T_os1_cam)
    T11 = rf.read_transforms_yaml(ex / "transforms.yaml")
    np.testing.assert_allclose(T11[:3, 3], [-0.13165462, 0.03870398, -0.17253834], rtol=0, atol=1e-15)
    # camera optical axis = os1 -x, camera right = os1 +y, camera down = os1 -z (note §2.6)
    np.testing.assert_allclose(T11[:3, :3], [[0, 0, -1], [1, 0, 0], [0, -1, 0]], atol=0.05)  # ~2 deg
    T10 = rf.read_transforms_yaml(realdata / "rellis3d_v1.0" / "utils/example/transforms.yaml")
    np.testing.assert_allclose(T10[:3, 3], [-0.362996576109623, 0.060237225768389635, -0.18926884540339461])
    dR = T10[:3, :3].T @ T11[:3, :3]
    assert np.degrees(np.arccos((np.trace(dR) - 1) / 2)) == pytest.approx(1.66, abs=0.01)
    assert np.linalg.norm(T10[:3, 3] - T11[:3, 3]) == pytest.approx(0.233, abs=0.001)
    Tv = rf.read_vel2os1_yaml(ex / "vel2os1.yaml")
    np.testing.assert_allclose(Tv[:3, 3], [-0.25209722874775564, 0.0010963734677045065, -0.09197253613570998])
    np.testing.assert_allclose(Tv[:3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-3)  # about 180 deg yaw
    # the name of the image and of the PLY
    assert rf.parse_stamped_name("frame000104-1581624663_149.jpg") == (104, 1581624663_149_000_000)
    assert (ex / rf.image_file_name(104, 1581624663_149_000_000)).is_file()
    assert (ex / rf.ply_file_name(104, 1581624663_170_000_000)).is_file()
    assert (ex / rf.scan_file_name(104)).is_file()


def test_real_yaml_written_like_the_dataset(realdata, tmp_path):
    for src, key in [(EXAMPLE / "transforms.yaml", rf.TRANSFORMS_KEY), (EXAMPLE / "vel2os1.yaml", rf.VEL2OS1_KEY),
                     (Path("rellis3d_v1.0/utils/example/transforms.yaml"), rf.TRANSFORMS_KEY)]:
        real = (realdata / src).read_text()
        T = rf.read_transforms_yaml(realdata / src, key=key)
        rf.write_transforms_yaml(tmp_path / "out.yaml", T, key=key)
        written = (tmp_path / "out.yaml").read_text()
        def skeleton(text):
            return re.sub(r": -?[0-9][0-9.e+-]*\n", ": N\n", text)
        assert skeleton(written) == skeleton(real)
        np.testing.assert_allclose(rf.read_transforms_yaml(tmp_path / "out.yaml", key=key), T, rtol=0, atol=1e-12)


def test_real_ply_is_the_bin_scan(realdata, tmp_path):
    ex = realdata / EXAMPLE
    ply = rf.read_ouster_ply(ex / "frame000104-1581624663_170.ply")
    pts = rf.read_bin(ex / "000104.bin")
    assert ply["x"].shape == (131_072,)
    np.testing.assert_array_equal(np.stack([ply["x"], ply["y"], ply["z"]], 1), pts[:, :3])  # bit-identical
    # intensity: .bin = float32(PLY intensity) / float32(65535), bit-exact in float32 arithmetic
    np.testing.assert_array_equal(ply["intensity"] / np.float32(65535), pts[:, 3])
    assert np.array_equal(ply["intensity"], np.round(ply["intensity"])) and ply["intensity"].max() == 754
    # column-major organisation: point i is ring i % 64; t (ns) is constant down a column
    np.testing.assert_array_equal(ply["ring"], np.arange(131_072) % 64)
    assert (ply["t"].reshape(2048, 64) == ply["t"].reshape(2048, 64)[:, :1]).all()
    valid = ply["range"] > 0
    np.testing.assert_array_equal(valid, pts[:, :3].any(axis=1))  # range 0 <=> the no-return (0, 0, 0) points
    ratio = ply["range"][valid] / 1000.0 / np.linalg.norm(pts[valid, :3], axis=1)
    assert np.median(ratio) == pytest.approx(1.0, abs=1e-3)  # range is in millimetres
    # rewriting all fields reproduces the release file byte for byte
    rf.write_ouster_ply(tmp_path / "re.ply", np.stack([ply["x"], ply["y"], ply["z"]], 1), ply["intensity"],
                        ply["ring"], ply["t"], ply["range"], reflectivity=ply["reflectivity"], noise=ply["noise"])
    assert (tmp_path / "re.ply").read_bytes() == (ex / "frame000104-1581624663_170.ply").read_bytes()


def _project_and_score(cam, T_cam_lidar, points, point_labels, label_img):
    """Count valid points (|xyz| > 0) with z > 0 landing inside the image; label agreement at floor(u), floor(v)."""
    valid = np.linalg.norm(points[:, :3], axis=1) > 0
    uv, z = cam.project(transform_points(T_cam_lidar, points[:, :3].astype(np.float64)))
    inside = valid & cam.in_view_mask(uv, z)
    agreement = None
    if point_labels is not None:
        u = np.floor(uv[inside, 0]).astype(int)
        v = np.floor(uv[inside, 1]).astype(int)
        pl, il = point_labels[inside], label_img[v, u]
        both = (pl > 0) & (il > 0)
        agreement = 100.0 * float((pl[both] == il[both]).mean())
    return int(inside.sum()), agreement, uv, z, valid


def test_real_projection_check(realdata):
    """The note's §4 check, with this module's readers and PinholeCamera (distortion + fold-back guard).

    Counts use 0 <= u < 1920, 0 <= v < 1200 and index the label image at floor(u), floor(v). They reproduce the
    note exactly (7,616 / 76.7 %, 7,675 / 59.3 %, 3,215 / 0.0 %, Velodyne 4,879); the tolerances leave room for a
    different boundary convention (round(u) with [-0.5, W-0.5) gives 7,615 for v1.1)."""
    ex = realdata / EXAMPLE
    pts = rf.read_bin(ex / "000104.bin")
    labels = (rf.read_label(ex / "000104.label") & 0xFFFF).astype(np.int64)
    label_img = cv2.imread(str(ex / "frame000104-1581624663_149.png"), cv2.IMREAD_UNCHANGED)
    assert label_img.shape == (1200, 1920) and label_img.dtype == np.uint8
    cam = PinholeCamera.from_intrinsics(*rf.read_camera_info_txt(ex / "camera_info.txt"), RELLIS_D, 1920, 1200)
    T_os1_cam = rf.read_transforms_yaml(ex / "transforms.yaml")
    T_os1_cam_v10 = rf.read_transforms_yaml(realdata / "rellis3d_v1.0/utils/example/transforms.yaml")

    n, agree, uv, z, valid = _project_and_score(cam, invert_transform(T_os1_cam), pts, labels, label_img)
    assert int((valid & (z > 0)).sum()) == 42_598
    assert abs(n - 7_616) <= 0.01 * 7_616, n
    assert abs(agree - 76.7) <= 1.5, agree
    # plain cv2.projectPoints without the fold-back guard would add ~1,100 wide-angle points folded into the image
    front = valid & (z > 0)
    naive, _ = cv2.projectPoints(transform_points(invert_transform(T_os1_cam), pts[front, :3].astype(np.float64)),
                                 np.zeros(3), np.zeros(3), cam.K, cam.D)
    naive = naive.reshape(-1, 2)
    n_naive = int(((naive[:, 0] >= 0) & (naive[:, 0] < 1920) & (naive[:, 1] >= 0) & (naive[:, 1] < 1200)).sum())
    assert n_naive > n + 1_000, (n_naive, n)

    n10, agree10, *_ = _project_and_score(cam, invert_transform(T_os1_cam_v10), pts, labels, label_img)
    assert abs(n10 - 7_675) <= 0.01 * 7_675, n10
    assert abs(agree10 - 59.3) <= 1.5, agree10

    # [R|t] used without inversion views the scene from the wrong side: points land, labels do not agree
    n_wrong, agree_wrong, *_ = _project_and_score(cam, T_os1_cam, pts, labels, label_img)
    assert abs(n_wrong - 3_215) <= 0.01 * 3_215, n_wrong
    assert agree_wrong < 1.0, agree_wrong

    vel = rf.read_bin(ex / "vel000104.bin")
    T_os1_vel = rf.read_vel2os1_yaml(ex / "vel2os1.yaml")
    n_vel, *_ = _project_and_score(cam, invert_transform(T_os1_cam) @ T_os1_vel, vel, None, None)
    assert abs(n_vel - 4_879) <= 0.01 * 4_879, n_vel
