"""``calibpipe import frames`` (pipeline/data/importers/frames.py): the real CLAIM KITTI example (tf against gt.json
to 1e-9, the projection, the png bytes, ``calibrate`` on 12 views), and small folders written here (PCD in ascii and
binary, KITTI .bin, PNG and JPEG): pairing by stem, ``--period``, ``--stamps``, both calibration forms, every bad
input as a one-line error."""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

from pipeline.core.geometry import euler_xyz_to_matrix, make_transform, matrix_to_quaternion_xyzw, transform_points
from pipeline.data.importers.drive_output import CAMERA_INFO_TOPIC, IMAGE_TOPIC, LIDAR_TOPIC, METADATA_NAME
from pipeline.data.importers.frames import CAMERA_FRAME, LIDAR_FRAME, natural_key
from pipeline.data.importers.source import RELATIVE_ORIGIN_NS
from pipeline.io.image_headers import image_size_of
from pipeline.io.mcap_reader import DriveReader
from pipeline.io.pcd import read_pcd
from tests.data.importers.imported_drive import decoded, drive_tf, one_line_error, run

CLAIM = Path("claim/example_dataset/KITTI")
CLAIM_SIZE = (1241, 376)
W, H = 32, 24
K = np.array([[40.0, 0.0, 16.5], [0.0, 41.0, 12.25], [0.0, 0.0, 1.0]])
DIST = np.array([-0.1, 0.02, 0.001, -0.002, 0.0])
T_CAM_LIDAR = make_transform(euler_xyz_to_matrix(-1.55, 0.02, -1.6), [0.05, -0.08, -0.27])


# ---------------------------------------------------------------------------------------------------- writing
def pcd_file(path: Path, xyzi: np.ndarray, kind: str = "binary", ring: np.ndarray | None = None,
             viewpoint: str = "0 0 0 1 0 0 0") -> None:
    """A PCD v0.7 file of float32 x, y, z, intensity (and uint16 ring) points, ``DATA ascii`` or ``binary``."""
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("intensity", "<f4")]
    fields += [("ring", "<u2")] if ring is not None else []
    points = np.zeros(len(xyzi), fields)
    for k, name in enumerate("x y z intensity".split()):
        points[name] = xyzi[:, k]
    if ring is not None:
        points["ring"] = ring
    names, sizes = " ".join(n for n, _ in fields), " ".join(t[-1] for _, t in fields)
    types, counts = " ".join("F" if t[1] == "f" else "U" for _, t in fields), " ".join("1" for _ in fields)
    header = (f"VERSION 0.7\nFIELDS {names}\nSIZE {sizes}\nTYPE {types}\nCOUNT {counts}\nWIDTH {len(points)}\n"
              f"HEIGHT 1\nVIEWPOINT {viewpoint}\nPOINTS {len(points)}\nDATA {kind}\n")
    if kind == "ascii":
        body = "".join(" ".join(repr(v.item()) for v in row) + "\n" for row in points).encode()
    else:
        body = points.tobytes()
    path.write_bytes(header.encode() + body)


def cloud_of(stem_index: int, n: int = 40) -> np.ndarray:
    """``(n, 4)`` float32 points in front of the camera, ``x`` offset by the stem's index so that frames differ."""
    rng = np.random.default_rng(stem_index)
    xyzi = np.column_stack([rng.uniform(4, 8, n) + stem_index, rng.uniform(-1, 1, n), rng.uniform(-0.5, 0.5, n),
                            rng.uniform(0, 1, n)])
    return xyzi.astype(np.float32)


def image_bytes(stem_index: int, ext: str = ".png", size: tuple[int, int] = (W, H)) -> bytes:
    rng = np.random.default_rng(100 + stem_index)
    return cv2.imencode(ext, rng.integers(0, 255, (size[1], size[0], 3)).astype(np.uint8))[1].tobytes()


def calibpipe_calib(path: Path, T: np.ndarray = T_CAM_LIDAR, size: tuple[int, int] = (W, H)) -> Path:
    path.write_text(yaml.safe_dump({"T_cam_lidar": T.tolist(), "width": size[0], "height": size[1],
                                    "K": K.tolist(), "D": DIST.tolist()}))
    return path


def claim_calib(path: Path, T: np.ndarray = T_CAM_LIDAR) -> Path:
    x, y, z, w = (float(v) for v in matrix_to_quaternion_xyzw(T[:3, :3]))
    path.write_text(json.dumps({"intrinsics": {"K": [K[0, 0], K[1, 1], K[0, 2], K[1, 2]], "D": DIST.tolist()},
                                "extrinsics": {"translation": T[:3, 3].tolist(), "rotation": [w, x, y, z]}}))
    return path


def frames_dir(root: Path, stems: tuple[str, ...] = ("000000", "000001", "000002"), clouds: str = "pcd",
               images: str = "img", kind: str = "binary", ext: str = ".png") -> Path:
    """``root/clouds/STEM.pcd`` (or ``.bin`` for ``velodyne``) and ``root/images/STEM.ext``; frame ``k`` of ``stems``
    gets :func:`cloud_of` ``(k)`` and :func:`image_bytes` ``(k)``."""
    (root / clouds).mkdir(parents=True)
    (root / images).mkdir()
    for k, stem in enumerate(stems):
        if clouds == "velodyne":
            cloud_of(k).tofile(root / clouds / f"{stem}.bin")
        else:
            pcd_file(root / clouds / f"{stem}.pcd", cloud_of(k), kind)
        (root / images / f"{stem}{ext}").write_bytes(image_bytes(k, ext))
    return root


def imported(tmp_path: Path, root: Path, *options: str, calib: Path | None = None) -> Path:
    out = tmp_path / "drive.mcap"
    calib = calibpipe_calib(tmp_path / "calib.yaml") if calib is None else calib
    assert run(["import", "frames", str(root), "--calib", str(calib), "--out", str(out), *options]) == 0
    return out


# ---------------------------------------------------------------------------------------------------- the CLAIM example
def quaternion_wxyz_matrix(w: float, x: float, y: float, z: float) -> np.ndarray:
    """The rotation of a unit quaternion written scalar first (written out here, not calibpipe's own function)."""
    n = np.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def gt_json(realdata: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(T_cam_lidar, K)`` of the example's gt.json, parsed here."""
    doc = json.loads((realdata / CLAIM / "gt.json").read_text())
    fx, fy, cx, cy = doc["intrinsics"]["K"]
    T = make_transform(quaternion_wxyz_matrix(*doc["extrinsics"]["rotation"]), doc["extrinsics"]["translation"])
    return T, np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]])


@pytest.fixture(scope="module")
def claim_mcap(realdata: Path, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("claim") / "claim.mcap"
    source = realdata / CLAIM
    assert run(["import", "frames", str(source), "--calib", str(source / "gt.json"), "--period", "0.1", "--frames",
                "0:12", "--out", str(out)]) == 0
    return out


def test_claim_drive_tf_is_gt_json_to_1e9(claim_mcap: Path, realdata: Path) -> None:
    T, K_gt = gt_json(realdata)
    np.testing.assert_allclose(drive_tf(claim_mcap), T, rtol=0, atol=1e-9)
    reader = DriveReader(claim_mcap)
    info = reader.camera_info(CAMERA_INFO_TOPIC)
    assert (info.width, info.height) == CLAIM_SIZE and not info.D.any() and info.frame_id == CAMERA_FRAME
    np.testing.assert_array_equal(info.K, K_gt)
    assert reader.static_transforms()[0][:2] == (LIDAR_FRAME, CAMERA_FRAME)
    assert {(t.topic, t.count) for t in reader.inventory.topics} == {
        ("/tf_static", 1), (LIDAR_TOPIC, 12), (IMAGE_TOPIC, 12), (CAMERA_INFO_TOPIC, 12)}


def test_claim_first_cloud_lands_on_gt_jsons_pixels(claim_mcap: Path, realdata: Path) -> None:
    reader = DriveReader(claim_mcap)
    camera = reader.camera_info(CAMERA_INFO_TOPIC).camera()
    xyz = next(reader.clouds(LIDAR_TOPIC, [0])).xyz.astype(np.float64)
    np.testing.assert_array_equal(xyz, read_pcd(realdata / CLAIM / "pcd" / "000000.pcd").points)
    uv, z = camera.project(transform_points(drive_tf(claim_mcap), xyz))
    inside = camera.in_view_mask(uv, z)
    T, K_gt = gt_json(realdata)
    h = transform_points(T, xyz) @ K_gt.T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv_gt = h[:, :2] / h[:, 2:]
    inside_gt = (h[:, 2] > 0) & (uv_gt[:, 0] >= 0) & (uv_gt[:, 0] < CLAIM_SIZE[0]) & (uv_gt[:, 1] >= 0) & (
        uv_gt[:, 1] < CLAIM_SIZE[1])
    assert inside.sum() > 15_000  # about 19k points of an HDL-64E scan fall into image_2
    assert np.array_equal(inside, inside_gt)
    assert np.abs(uv[inside] - uv_gt[inside]).max() < 1e-6


def test_claim_png_bytes_pass_through_in_stem_order(claim_mcap: Path, realdata: Path) -> None:
    files = sorted((realdata / CLAIM / "img").iterdir())[:12]
    messages = decoded(claim_mcap, IMAGE_TOPIC)
    assert [m.format for m in messages] == ["png"] * 12
    assert [bytes(m.data) for m in messages] == [f.read_bytes() for f in files]
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in messages] == [
        RELATIVE_ORIGIN_NS + k * 100_000_000 for k in range(12)]
    with open(claim_mcap, "rb") as f:
        (record,) = list(make_reader(f).iter_metadata())
    assert record.name == METADATA_NAME and record.metadata["format"] == "frames"
    assert record.metadata["source"] == "frames KITTI (pcd/, img/, 20 frames)" and record.metadata["frames"] == "0:12:1"


@pytest.mark.slow
def test_claim_drive_calibrates_end_to_end(claim_mcap: Path, realdata: Path, tmp_path: Path) -> None:
    report = tmp_path / "report.json"
    started = time.perf_counter()
    assert run(["calibrate", str(claim_mcap), "--no-chain", "--out", str(report)]) == 0
    seconds = time.perf_counter() - started
    content = json.loads(report.read_text())
    assert content["frames"]["pairs"] == 12 and content["frames"]["pairing_clock"] == "header.stamp"
    assert content["drive"]["lidar_frame"] == LIDAR_FRAME and content["drive"]["camera_frame"] == CAMERA_FRAME
    np.testing.assert_allclose(content["initial"]["T_cam_lidar"], gt_json(realdata)[0], rtol=0, atol=1e-9)
    assert isinstance(content["quality"]["accepted"], bool)
    print(f"claim calibrate: accepted {content['quality']['accepted']} in {seconds:.1f} s")


# ---------------------------------------------------------------------------------------------------- small folders
def test_image_size_of_reads_png_and_jpeg_headers() -> None:
    for ext in (".png", ".jpg"):
        assert image_size_of(image_bytes(0, ext, (13, 7))) == (13, 7)
    progressive = cv2.imencode(".jpg", np.zeros((30, 40, 3), np.uint8), [cv2.IMWRITE_JPEG_PROGRESSIVE, 1])[1]
    assert image_size_of(progressive.tobytes()) == (40, 30)
    assert image_size_of(b"GIF89a") is None and image_size_of(image_bytes(0, ".jpg")[:10]) is None


def test_stems_pair_in_natural_order_and_period_stamps(tmp_path: Path) -> None:
    root = frames_dir(tmp_path / "dir", stems=("frame10", "frame9", "frame2"), kind="ascii")
    out = imported(tmp_path, root, "--period", "0.25")
    reader = DriveReader(out)
    assert sorted(["frame10", "frame9", "frame2"], key=natural_key) == ["frame2", "frame9", "frame10"]
    order = [2, 1, 0]  # frames_dir gave frame10 index 0, frame9 1, frame2 2
    for position, k in enumerate(order):
        np.testing.assert_array_equal(next(reader.clouds(LIDAR_TOPIC, [position])).xyz, cloud_of(k)[:, :3])
    assert [bytes(m.data) for m in decoded(out, IMAGE_TOPIC)] == [image_bytes(k) for k in order]
    expected = [RELATIVE_ORIGIN_NS + k * 250_000_000 for k in range(3)]
    assert [s.stamp_ns for s in reader.stamps(LIDAR_TOPIC)] == expected
    assert [s.stamp_ns for s in reader.stamps(IMAGE_TOPIC)] == expected
    assert [s.log_time_ns for s in reader.stamps(CAMERA_INFO_TOPIC)] == expected


def test_stamps_file_is_read_exactly(tmp_path: Path) -> None:
    root = frames_dir(tmp_path / "dir")
    stamps = tmp_path / "times.txt"
    stamps.write_text("0.000000001\n0.103725813\n1.5e-1\n\n")
    out = imported(tmp_path, root, "--stamps", str(stamps))
    expected = [RELATIVE_ORIGIN_NS + ns for ns in (1, 103_725_813, 150_000_000)]
    assert [s.stamp_ns for s in DriveReader(out).stamps(LIDAR_TOPIC)] == expected
    assert [s.stamp_ns for s in DriveReader(out).stamps(IMAGE_TOPIC)] == expected


@pytest.mark.parametrize("form", ["calibpipe", "claim"])
def test_both_calibration_forms_give_the_tf_and_camera(tmp_path: Path, form: str) -> None:
    root = frames_dir(tmp_path / "dir")
    calib = calibpipe_calib(tmp_path / "c.yaml") if form == "calibpipe" else claim_calib(tmp_path / "gt.json")
    out = imported(tmp_path, root, "--period", "0.1", calib=calib)
    np.testing.assert_allclose(drive_tf(out), T_CAM_LIDAR, rtol=0, atol=1e-9)
    info = DriveReader(out).camera_info(CAMERA_INFO_TOPIC)
    assert (info.width, info.height, info.frame_id) == (W, H, CAMERA_FRAME)
    np.testing.assert_allclose(info.K, K, atol=1e-12)
    np.testing.assert_allclose(info.D, DIST, atol=1e-12)


def test_the_claim_quaternion_is_scalar_first(tmp_path: Path) -> None:
    root = frames_dir(tmp_path / "dir")
    T = make_transform(euler_xyz_to_matrix(0.3, -0.2, 0.5), [0.1, 0.2, 0.3])
    calib = claim_calib(tmp_path / "gt.json", T)
    assert json.loads(calib.read_text())["extrinsics"]["rotation"][0] == pytest.approx(
        matrix_to_quaternion_xyzw(T[:3, :3])[3])  # w first
    np.testing.assert_allclose(drive_tf(imported(tmp_path, root, "--period", "0.1", calib=calib)), T, atol=1e-9)
    doc = json.loads(calib.read_text())
    w, x, y, z = doc["extrinsics"]["rotation"]
    doc["extrinsics"]["rotation"] = [x, y, z, w]  # an xyzw quaternion written into the file by mistake
    calib.write_text(json.dumps(doc))
    out = imported(tmp_path, root, "--period", "0.1", "--force", calib=calib)
    R = drive_tf(out)[:3, :3]
    assert np.degrees(np.arccos((np.trace(R.T @ T[:3, :3]) - 1) / 2)) > 20


def test_kitti_bin_and_jpeg_folders(tmp_path: Path) -> None:
    root = frames_dir(tmp_path / "dir", clouds="velodyne", images="image", ext=".jpg")
    out = imported(tmp_path, root, "--period", "0.1", "--frames", "1:")
    messages = decoded(out, IMAGE_TOPIC)
    assert [(m.format, bytes(m.data)) for m in messages] == [("jpeg", image_bytes(k, ".jpg")) for k in (1, 2)]
    np.testing.assert_array_equal(next(DriveReader(out).clouds(LIDAR_TOPIC, [0])).xyz, cloud_of(1)[:, :3])
    (cloud, _) = decoded(out, LIDAR_TOPIC)
    assert cloud.point_step == 16 and cloud.header.frame_id == LIDAR_FRAME


def test_pcd_rings_and_intensity_are_kept(tmp_path: Path) -> None:
    root = frames_dir(tmp_path / "dir", stems=("a",))
    ring = np.arange(40, dtype=np.uint16) % 32
    pcd_file(root / "pcd" / "a.pcd", cloud_of(0), "binary", ring=ring)
    (cloud,) = decoded(imported(tmp_path, root, "--period", "1"), LIDAR_TOPIC)
    assert cloud.point_step == 18 and [f.name for f in cloud.fields] == ["x", "y", "z", "intensity", "ring"]
    points = np.frombuffer(bytes(cloud.data), np.dtype([("xyzi", "<f4", 4), ("ring", "<u2")]))
    np.testing.assert_array_equal(points["ring"], ring)
    np.testing.assert_array_equal(points["xyzi"], cloud_of(0))


# ---------------------------------------------------------------------------------------------------- refused
def _mkdir(path: Path) -> None:
    path.mkdir()


def _unlink(path: Path) -> None:
    path.unlink()


def _write(data: bytes):
    def change(path: Path) -> None:
        path.write_bytes(data)
    return change


@pytest.mark.parametrize(("target", "change", "expected"), [
    ("velodyne", _mkdir, "holds both pcd/ and velodyne/ (expected one folder of LiDAR clouds"),
    ("image", _mkdir, "holds both img/ and image/"),
    ("img/000001.png", _unlink, "pcd/000001.pcd: no file of stem '000001' in "),
    ("pcd/000002.pcd", _unlink, "img/000002.png: no file of stem '000002' in "),
    ("pcd/000001.bin", _write(b"\0" * 16), "pcd/000001.pcd: 000001.bin has the same name"),
    ("img/000003.png", _write(image_bytes(3)), "img/000003.png: no file of stem '000003'"),
    ("pcd/000001.pcd", lambda p: pcd_file(p, cloud_of(1), viewpoint="1 0 0 1 0 0 0"), "VIEWPOINT"),
    ("pcd/000001.pcd", _write(b"VERSION 0.7\nFIELDS x y\n"), "pcd/000001.pcd: "),
    ("img/000002.png", _write(image_bytes(2, ".png", (W + 1, H))), "is 33 x 24 pixels, expected 32 x 24"),
    ("img/000001.png", _write(b"not an image"), "not a PNG or JPEG file"),
])
def test_bad_folders_and_files_are_one_line_errors(tmp_path: Path, capsys, target: str, change,
                                                   expected: str) -> None:
    root = frames_dir(tmp_path / "dir")
    path = root / target
    change(path)
    calib = calibpipe_calib(tmp_path / "calib.yaml")
    out = tmp_path / "drive.mcap"
    err = one_line_error(capsys, 1, ["import", "frames", str(root), "--calib", str(calib), "--period", "0.1",
                                     "--out", str(out)], expected)
    assert str(root) in err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["calib.yaml", "dir"]


def test_missing_folders_are_one_line_errors(tmp_path: Path, capsys) -> None:
    calib = str(calibpipe_calib(tmp_path / "calib.yaml"))
    out = str(tmp_path / "d.mcap")
    base = ["--calib", calib, "--period", "0.1", "--out", out]
    one_line_error(capsys, 1, ["import", "frames", str(tmp_path / "nope"), *base], "nope: not a folder")
    (tmp_path / "empty").mkdir()
    one_line_error(capsys, 1, ["import", "frames", str(tmp_path / "empty"), *base],
                   "no pcd/ or velodyne/ folder (expected LiDAR clouds")
    (tmp_path / "empty" / "velodyne").mkdir()
    one_line_error(capsys, 1, ["import", "frames", str(tmp_path / "empty"), *base], "no img/ or image/ folder")
    (tmp_path / "empty" / "img").mkdir()
    one_line_error(capsys, 1, ["import", "frames", str(tmp_path / "empty"), *base],
                   "velodyne: no clouds (.pcd, .bin files)")


@pytest.mark.parametrize(("options", "expected"), [
    (["--period", "fast"], "--period fast: expected a positive time in seconds"),
    (["--period", "-0.1"], "--period -0.1: expected a positive time"),
    (["--period", "1e-10"], "to the nanosecond at most"),
    ([], "--period SECONDS or --stamps FILE is needed"),
    (["--period", "0.1", "--stamps", "times.txt"], "--period and --stamps: give one of them"),
    (["--period", "0.1", "--vehicle", "a/b"], "--vehicle"),
])
def test_bad_options_are_usage_errors(tmp_path: Path, capsys, options: list[str], expected: str) -> None:
    root = frames_dir(tmp_path / "dir")
    calib = calibpipe_calib(tmp_path / "calib.yaml")
    one_line_error(capsys, 2, ["import", "frames", str(root), "--calib", str(calib), "--out",
                               str(tmp_path / "d.mcap"), *options], expected)
    one_line_error(capsys, 2, ["import", "frames", str(root), "--period", "0.1", "--out", str(tmp_path / "d.mcap")],
                   "Missing option '--calib'")


@pytest.mark.parametrize(("text", "expected"), [
    ("0.1\n0.2\n", "has 2 times, expected 3"),
    ("0.1\n0.2\n0.3\n0.4\n", "has 4 times, expected 3"),
    ("0.1\n0.1\n0.3\n", "line 2: 0.100000000 s is not after line 1's"),
    ("0.1\nsoon\n0.3\n", "line 2: expected one time in seconds"),
    ("0.1\n\n0.3\n", "line 2 is empty"),
    ("-1\n0\n1\n", "line 1: expected a time in seconds >= 0"),
])
def test_bad_stamps_files_are_one_line_errors(tmp_path: Path, capsys, text: str, expected: str) -> None:
    root = frames_dir(tmp_path / "dir")
    stamps = tmp_path / "times.txt"
    stamps.write_text(text)
    calib = calibpipe_calib(tmp_path / "calib.yaml")
    one_line_error(capsys, 1, ["import", "frames", str(root), "--calib", str(calib), "--stamps", str(stamps),
                               "--out", str(tmp_path / "d.mcap")], str(stamps), expected)
    one_line_error(capsys, 1, ["import", "frames", str(root), "--calib", str(calib), "--stamps",
                               str(tmp_path / "none.txt"), "--out", str(tmp_path / "d.mcap")], "none.txt: missing")


def _claim_doc(**change) -> str:
    doc = {"intrinsics": {"K": [40.0, 41.0, 16.5, 12.25], "D": [0, 0, 0, 0, 0]},
           "extrinsics": {"translation": [0.0, 0.0, 0.0], "rotation": [1.0, 0.0, 0.0, 0.0]}}
    for key, value in change.items():
        section, name = key.split("__")
        if value is None:
            del doc[section][name]
        else:
            doc[section][name] = value
    return json.dumps(doc)


@pytest.mark.parametrize(("name", "text", "expected"), [
    ("gt.json", _claim_doc(extrinsics__rotation=None), "missing key 'extrinsics.rotation'"),
    ("gt.json", _claim_doc(extrinsics__rotation=[0, 0, 0, 0]), "the zero quaternion is not a rotation"),
    ("gt.json", _claim_doc(intrinsics__K=[40.0, 41.0, 16.5]), "key 'intrinsics.K': expected 4 finite numbers"),
    ("gt.json", '{"intrinsics": {"K": [1, 1, 1, 1]}, ', "not valid YAML or JSON"),
    ("calib.yaml", yaml.safe_dump({"T_cam_lidar": T_CAM_LIDAR.tolist(), "width": 64, "height": 48,
                                   "K": K.tolist(), "D": DIST.tolist()}),
     "the intrinsics are for 64x48 images, the frames are 32x24"),
    ("calib.yaml", yaml.safe_dump({"width": W, "height": H, "K": K.tolist(), "D": DIST.tolist()}), "--calib "),
    ("calib.yaml", yaml.safe_dump({"T_cam_lidar": (2 * np.eye(4)).tolist(), "width": W, "height": H,
                                   "K": K.tolist(), "D": DIST.tolist()}), "not a rigid transform"),
])
def test_bad_calibration_files_are_one_line_errors(tmp_path: Path, capsys, name: str, text: str,
                                                   expected: str) -> None:
    root = frames_dir(tmp_path / "dir")
    calib = tmp_path / name
    calib.write_text(text)
    out = tmp_path / "d.mcap"
    one_line_error(capsys, 1, ["import", "frames", str(root), "--calib", str(calib), "--period", "0.1", "--out",
                               str(out)], f"--calib {calib}", expected)
    assert not out.exists()
