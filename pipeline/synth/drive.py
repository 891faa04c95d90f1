"""Synthetic logged drives: a vehicle driving through a scene, recorded as a ROS 2 MCAP with known ground truth.

``drives/drive_NN.mcap`` holds, as a rosbag2 recording of the RELLIS-3D vehicle would:

=====================================  ===================================  =========================================
topic                                  type                                 content
=====================================  ===================================  =========================================
``/tf_static``                         ``tf2_msgs/msg/TFMessage``           ``base_link -> <lidar frame>`` (true) and
                                                                            ``base_link -> camera optical frame``
                                                                            (the *initial guess*: miscalibrated)
``/velodyne_points`` or                ``sensor_msgs/msg/PointCloud2``      Velodyne XYZIRT layout (32 beams,
``/os1_cloud_node/points``                                                  point_step 22) or the Ouster driver's
                                                                            (64x2048 organised, point_step 48)
``/pylon_camera_node/image_raw/        ``sensor_msgs/msg/CompressedImage``  jpeg; or ``.../image_raw`` with raw
compressed``                                                                ``sensor_msgs/msg/Image`` (bgr8)
``/pylon_camera_node/camera_info``     ``sensor_msgs/msg/CameraInfo``       plumb_bob, one per image
=====================================  ===================================  =========================================

Clocks: scans every 100 ms; each camera frame is stamped ``time_offset_ms`` (plus Gaussian jitter of
``time_jitter_ms``) after its scan; log times add a recorder delay of about ``recorder_delay_ms``. By default scan and
image are rendered at the same vehicle pose, so the extrinsic is exact whatever the stamps say; with
``synth.drive_sensor_timing: own`` the image is rendered at the pose of its own stamp (the vehicle drives on at
:data:`SPEED_M_S` in between; each scan is still rendered at one instant, not swept over its 100 ms).
``synth.drive_frame_spacing_m`` records one scan every so many metres instead of every scan (consecutive scans then
are that far apart, stamped ``spacing / SPEED_M_S`` apart), for drives of distinct views over tens of metres.

The initial guess is ``T_cam_lidar_initial = H @ T_cam_lidar`` where ``H`` (the miscalibration, applied to points in
the camera frame as in :mod:`pipeline.core.geometry`) has per-axis angles and offsets uniform in
``synth.drive_miscalibration_deg`` / ``synth.drive_miscalibration_m``. ``drive_NN.truth.json`` beside the drive holds
``T_cam_lidar`` (true), ``T_cam_lidar_initial``, ``H`` and its per-axis values; with either option above also each
scan's and each image's station along the path (``scan_stations_m``, ``image_stations_m``, metres).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from joblib import Parallel, delayed

from pipeline.config import SynthConfig
from pipeline.core.geometry import describe_transform, invert_transform, matrix_to_euler_xyz, sample_perturbation
from pipeline.io.mcap_writer import DriveWriter
from pipeline.io.pointcloud2 import LAYOUTS
from pipeline.synth.rig import Rig, T_base_os1, rellis_camera, sample_rig
from pipeline.synth.scene import Scene, SceneParams, generate_scene
from pipeline.synth.sensors import LIDAR_MODELS, LidarScan, render_camera, scan_lidar

SPEED_M_S = 3.0  # vehicle speed along the drive path
SCAN_PERIOD_NS = 100_000_000
MOUNT_HEIGHT_M = 1.8  # the Ouster's height above the ground (fixed during a drive)
FIRST_STAMP_S = 1_700_000_000
BASE_FRAME = "base_link"
CAMERA_FRAME = "pylon_camera_optical"
CAMERA_TOPIC = "/pylon_camera_node"
LIDARS = {  # layout -> (sensor model, frame_id, topic)
    "velodyne": ("vel", "velodyne", "/velodyne_points"),
    "ouster": ("os1", "os1_lidar", "/os1_cloud_node/points"),
}


def _cloud_points(scan: LidarScan, layout: str) -> np.ndarray:
    """The scan as a structured array in the driver's PointCloud2 layout (Ouster: rows of rings, 64 x 2048)."""
    n = len(scan.points)
    points = np.zeros(n, dtype=LAYOUTS[layout])
    points["x"], points["y"], points["z"] = scan.points[:, 0], scan.points[:, 1], scan.points[:, 2]
    points["intensity"] = scan.points[:, 3]
    points["ring"] = scan.ring
    if layout == "velodyne":
        points["time"] = scan.time_offset_s
        return points
    points["t"] = (scan.time_offset_s * 1e9).astype(np.uint32)
    points["range"] = np.round(scan.range_m * 1000.0).astype(np.uint32)
    beams = LIDAR_MODELS["os1"].beams
    return points.reshape(-1, beams).T.copy()  # column-major scan order -> (rings, columns)


def _render_frame(scene: Scene, rig: Rig, T_lidar_in_os1: np.ndarray, camera_rays: np.ndarray, T_world_os1: np.ndarray,
                  T_world_os1_at_image: np.ndarray, sensor: str, layout: str,
                  seed: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    scan = scan_lidar(scene, LIDAR_MODELS[sensor], T_world_os1 @ T_lidar_in_os1, rng)
    image = render_camera(scene, camera_rays, T_world_os1_at_image @ rig.T_os1_cam, rng).image_bgr
    return _cloud_points(scan, layout), image


def _pose(scene: Scene, rng: np.random.Generator, station: float) -> np.ndarray:
    """``T_world_os1`` of the vehicle on the road centre at ``station`` metres along the path."""
    return (scene.sample_vehicle_pose(rng, station=station, lateral_sigma_m=0.0, yaw_sigma_rad=0.0, clearance_m=0.0)
            @ T_base_os1(MOUNT_HEIGHT_M))


def write_drive(drives_dir: Path, drive_index: int, synth: SynthConfig, jobs: int, rig: Rig | None = None,
                initial: np.ndarray | None = None) -> dict:
    """Render and record ``drives_dir/drive_NN.mcap`` and its ``.truth.json``; returns the truth. ``rig`` replaces the
    drive's own mounting and ``initial`` (a ``T_cam_lidar``) the perturbed guess its ``/tf_static`` logs, e.g. for a
    fleet whose vehicles keep one mounting and one logged extrinsic over many drives (the other draws stay the
    same)."""
    drives_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng([synth.seed, 1, drive_index])
    sensor, lidar_frame, lidar_topic = LIDARS[synth.drive_lidar_layout]
    frames = synth.drive_frames
    spacing = synth.drive_frame_spacing_m
    travel = SPEED_M_S * frames * SCAN_PERIOD_NS / 1e9 if spacing is None else spacing * frames
    period_ns = SCAN_PERIOD_NS if spacing is None else int(round(spacing / SPEED_M_S * 1e9))
    scene = generate_scene(rng, SceneParams(path_length_m=travel + 40.0, n_on_road=0.0))  # the vehicle drives the road
    sampled = sample_rig(rng)
    rig = sampled if rig is None else rig
    T_os1_lidar = rig.T_os1_vel if sensor == "vel" else np.eye(4)
    T_cam_lidar = rig.T_cam_os1 @ T_os1_lidar
    H, params = sample_perturbation(rng, np.deg2rad(synth.drive_miscalibration_deg), synth.drive_miscalibration_m)
    T_cam_lidar_initial = H @ T_cam_lidar if initial is None else np.asarray(initial, dtype=np.float64)
    if initial is not None:  # the truth file's miscalibration is then the given guess's
        H = T_cam_lidar_initial @ invert_transform(T_cam_lidar)
        params = np.concatenate([H[:3, 3], matrix_to_euler_xyz(H[:3, :3])])
    T_base_lidar = T_base_os1(MOUNT_HEIGHT_M) @ T_os1_lidar
    T_base_camera_initial = T_base_lidar @ invert_transform(T_cam_lidar_initial)

    camera = rellis_camera(synth.width, synth.height)
    rays = camera.pixel_grid_rays()
    start = 15.0
    stations = [start + (SPEED_M_S * i * SCAN_PERIOD_NS / 1e9 if spacing is None else spacing * i)
                for i in range(frames)]
    poses = [_pose(scene, rng, station) for station in stations]
    offsets_ns = (synth.time_offset_ms + rng.normal(0.0, synth.time_jitter_ms, frames)) * 1e6
    if synth.drive_sensor_timing == "own":  # the vehicle drives on between the scan's stamp and the image's
        image_stations = [s + SPEED_M_S * offset / 1e9 for s, offset in zip(stations, offsets_ns)]
        image_rng = np.random.default_rng([synth.seed, 1, drive_index, 1])  # keeps rng's draws as without it
        image_poses = [_pose(scene, image_rng, station) for station in image_stations]
    else:
        image_stations, image_poses = stations, poses
    rendered = Parallel(n_jobs=jobs)(
        delayed(_render_frame)(scene, rig, T_os1_lidar, rays, pose, image_pose, sensor, synth.drive_lidar_layout,
                               (synth.seed, 1, drive_index, i))
        for i, (pose, image_pose) in enumerate(zip(poses, image_poses))
    )

    t0 = FIRST_STAMP_S * 1_000_000_000 + drive_index * 3_600_000_000_000
    delay = synth.recorder_delay_ms * 1e6
    path = drives_dir / f"drive_{drive_index:02d}.mcap"
    image_topic = f"{CAMERA_TOPIC}/image_raw" + ("/compressed" if synth.drive_image == "jpeg" else "")
    with DriveWriter(path) as writer:
        writer.write_tf_static(
            [(BASE_FRAME, lidar_frame, T_base_lidar), (BASE_FRAME, CAMERA_FRAME, T_base_camera_initial)],
            stamp_ns=t0, log_time_ns=t0 + int(delay),
        )
        for i, (cloud, image) in enumerate(rendered):
            scan_stamp = t0 + i * period_ns
            image_stamp = scan_stamp + int(offsets_ns[i])
            scan_log = scan_stamp + int(delay * rng.uniform(0.8, 1.2))
            image_log = image_stamp + int(delay * rng.uniform(0.8, 1.2))
            writer.write_cloud(
                lidar_topic, scan_stamp, scan_log, lidar_frame, cloud, height=cloud.shape[0] if cloud.ndim == 2 else 1
            )
            writer.write_camera_info(f"{CAMERA_TOPIC}/camera_info", image_stamp, image_log, CAMERA_FRAME,
                                     camera.width, camera.height, camera.K, camera.D)
            if synth.drive_image == "jpeg":
                writer.write_compressed_image(image_topic, image_stamp, image_log, CAMERA_FRAME, image)
            else:
                writer.write_image(image_topic, image_stamp, image_log, CAMERA_FRAME, image, encoding="bgr8")

    truth = {
        "drive": path.name,
        "conventions": "T_a_b maps points in frame b into frame a; camera optical frame; "
        "T_cam_lidar_initial = H @ T_cam_lidar (H applied to points in the camera frame)",
        "lidar_frame": lidar_frame,
        "camera_frame": CAMERA_FRAME,
        "lidar_topic": lidar_topic,
        "image_topic": image_topic,
        "frames": frames,
        "T_cam_lidar": describe_transform(T_cam_lidar),
        "T_cam_lidar_initial": describe_transform(T_cam_lidar_initial),
        "miscalibration": {
            "H": H.tolist(),
            "translation_cm": (params[:3] * 100).tolist(),
            "rpy_deg": np.rad2deg(params[3:]).tolist(),
        },
        "time_offset_ms": {"mean": synth.time_offset_ms, "jitter": synth.time_jitter_ms},
    }
    if spacing is not None or synth.drive_sensor_timing != "shared":  # (left out by default: the old bytes)
        truth.update(scan_stations_m=stations, image_stations_m=image_stations, sensor_timing=synth.drive_sensor_timing)
    with open(drives_dir / f"drive_{drive_index:02d}.truth.json", "w") as f:
        json.dump(truth, f, indent=1)
    return truth
