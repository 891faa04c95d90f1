"""The synthetic vehicle's sensor rig, mounted as on the RELLIS-3D vehicle, and its poses in the world.

Frames (``T_a_b`` maps points in b into a, metres, radians; see :mod:`pipeline.core.geometry`):

- ``world``: x east, y north, z up (the scene's frame).
- ``base``: the vehicle, x forward, y left, z up, origin on the ground below the Ouster.
- ``os1``: the Ouster OS1-64 frame as RELLIS-3D defines it: z up, **x pointing backward** (the camera looks
  along ``-x``), so ``T_base_os1`` is a 180° yaw plus the mounting height.
- ``vel``: the Velodyne Ultra Puck, about 180° of yaw from ``os1`` (x forward), ``T_os1_vel`` from
  ``vel2os1.yaml``.
- ``cam``: the camera optical frame (x right, y down, z forward); ``T_os1_cam`` is the camera's pose in the
  Ouster frame, the value RELLIS-3D's ``transforms.yaml`` holds.

The nominal values are RELLIS-3D's published ones (v1.1 ``transforms.yaml``, ``vel2os1.yaml``); every
sequence gets its own small deviation from them, as a re-mounted sensor would, so that a reader that assumes
the example's values fails a test. Vehicle poses come from :meth:`pipeline.synth.scene.Scene.sample_vehicle_pose`
(on the terrain, tilted to it); the dataset writer adds per-frame attitude jitter and mounting height.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import euler_xyz_to_matrix, make_transform, quaternion_xyzw_to_matrix
from pipeline.io.rellis_files import RELLIS_CAMERA_INFO, RELLIS_DISTORTION, RELLIS_IMAGE_SIZE

# RELLIS-3D v1.1 utils/example/transforms.yaml (camera pose in the Ouster frame), q given as x, y, z, w here.
NOMINAL_T_OS1_CAM = make_transform(
    quaternion_xyzw_to_matrix([0.51206185, 0.49024953, -0.49228464, -0.50507811]),
    [-0.13165462, 0.03870398, -0.17253834],
)
# RELLIS-3D utils/example/vel2os1.yaml (Velodyne points into the Ouster frame).
NOMINAL_T_OS1_VEL = make_transform(
    quaternion_xyzw_to_matrix(
        [0.00021657374105704352, -0.0001811754269666679, 0.9999999421723929, 0.00018954284517174916]
    ),
    [-0.25209722874775564, 0.0010963734677045065, -0.09197253613570998],
)
T_BASE_OS1_ROTATION = euler_xyz_to_matrix(0.0, 0.0, np.pi)  # os1 x points backward


def rellis_camera(width: int, height: int) -> PinholeCamera:
    """RELLIS-3D's Basler camera (intrinsics and plumb_bob distortion) scaled to ``width`` x ``height``."""
    fx, fy, cx, cy = RELLIS_CAMERA_INFO
    full = PinholeCamera.from_intrinsics(fx, fy, cx, cy, RELLIS_DISTORTION, *RELLIS_IMAGE_SIZE)
    return full if (width, height) == RELLIS_IMAGE_SIZE else full.scaled(width, height)


@dataclass(frozen=True)
class Rig:
    """One sequence's mounting: the true extrinsics written to its calibration files."""

    T_os1_cam: np.ndarray  # camera pose in the Ouster frame (transforms.yaml)
    T_os1_vel: np.ndarray  # Velodyne points into the Ouster frame (vel2os1.yaml)

    @property
    def T_cam_os1(self) -> np.ndarray:
        return np.linalg.inv(self.T_os1_cam)

    @property
    def T_cam_vel(self) -> np.ndarray:
        return np.linalg.inv(self.T_os1_cam) @ self.T_os1_vel


def _jitter(rng: np.random.Generator, max_deg: float, max_m: float) -> np.ndarray:
    angles = np.deg2rad(rng.uniform(-max_deg, max_deg, 3))
    return make_transform(euler_xyz_to_matrix(*angles), rng.uniform(-max_m, max_m, 3))


def sample_rig(rng: np.random.Generator, max_deviation_deg: float = 1.0, max_deviation_m: float = 0.02) -> Rig:
    """RELLIS-3D's nominal rig with a per-sequence deviation of up to ``max_deviation`` per axis."""
    return Rig(
        T_os1_cam=NOMINAL_T_OS1_CAM @ _jitter(rng, max_deviation_deg, max_deviation_m),
        T_os1_vel=NOMINAL_T_OS1_VEL @ _jitter(rng, max_deviation_deg, max_deviation_m),
    )


def T_base_os1(mount_height_m: float) -> np.ndarray:
    """The Ouster on the vehicle: ``mount_height_m`` above the base origin, x pointing backward."""
    return make_transform(T_BASE_OS1_ROTATION, [0.0, 0.0, mount_height_m])
