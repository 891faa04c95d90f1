"""Rigid-body geometry: transforms, quaternions, Euler angles and the miscalibration convention.

Conventions (used everywhere in calibpipe):

- ``T_a_b`` is a 4x4 float64 homogeneous rigid transform that maps points expressed in frame ``b`` into
  frame ``a``: ``p_a = T_a_b @ p_b``. Composition reads right to left: ``T_a_c = T_a_b @ T_b_c``.
- The extrinsic calibpipe estimates is ``T_cam_lidar``; the camera frame is the optical frame
  (x right, y down, z forward, REP-103 ``_optical``).
- Units: metres and radians. Points are ``(N, 3)`` arrays (rows are points).
- Quaternions are ``[x, y, z, w]`` (ROS/tf order) and always named ``quaternion_xyzw``. Functions return the
  representative with ``w >= 0``.
- Euler angles are ``(roll, pitch, yaw) = (rx, ry, rz)`` about the fixed x, y, z axes applied in that
  order, i.e. ``R = Rz(rz) @ Ry(ry) @ Rx(rx)`` (the same as LCCNet's ``Euler((rx, ry, rz), 'XYZ')``).
  In the camera optical frame, roll is about the camera x (right) axis, pitch about y (down), yaw about
  z (the optical axis).

Miscalibration convention:

- A perturbation ``H = Trans(t) @ R(rx, ry, rz)`` with every angle and offset drawn uniformly per axis
  from its range is applied to the LiDAR points *in the camera frame*: ``p_mis = H @ p_cam``. The
  miscalibrated extrinsic is therefore ``T_mis = H @ T_cam_lidar``.
- A network (or any estimator) predicts the *correction* ``C`` with ``C @ p_mis ≈ p_cam``, i.e. ``C ≈ H^-1``.
- After a chain of corrections ``C_1 .. C_k`` the residual ``E = C_k @ ... @ C_1 @ H`` is one 4x4 that is the
  identity for a perfect calibration; errors are read off ``E``.

(LCCNet's code stores ``H^-1`` as the target and applies it to the cloud; the difference is only which of the
two matrices is called the perturbation. calibpipe names the matrix applied to the points ``H`` and the
prediction ``C``, and tests the round trip both ways.)
"""

from __future__ import annotations

import numpy as np

TRANSLATION_AXES = ("x", "y", "z")  # names of the camera-frame offset axes, in array order
ROTATION_AXES = ("roll", "pitch", "yaw")  # names of the rotations about the camera's x, y, z (XYZ Euler order)
AXES = TRANSLATION_AXES + ROTATION_AXES  # the six names in the order of every per-axis array (masks, errors, steps)

__all__ = [
    "AXES",
    "ROTATION_AXES",
    "TRANSLATION_AXES",
    "axis_mask",
    "make_transform",
    "invert_transform",
    "transform_points",
    "quaternion_xyzw_to_matrix",
    "matrix_to_quaternion_xyzw",
    "euler_xyz_to_matrix",
    "matrix_to_euler_xyz",
    "rotation_angle",
    "sample_perturbation",
    "transform_error",
    "describe_transform",
    "keep_axes",
]


def make_transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Build a 4x4 ``T`` from a 3x3 rotation and a 3-vector translation (rotation first, then translation)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(rotation, dtype=np.float64)
    T[:3, 3] = np.asarray(translation, dtype=np.float64).reshape(3)
    return T


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Exact inverse of a rigid 4x4 transform (``T_b_a`` from ``T_a_b``); supports a leading batch axis."""
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply ``T_a_b`` to ``(N, 3)`` points in frame b; returns ``(N, 3)`` points in frame a (dtype kept)."""
    points = np.asarray(points)
    R = T[:3, :3].astype(points.dtype, copy=False)
    t = T[:3, 3].astype(points.dtype, copy=False)
    return points @ R.T + t


def quaternion_xyzw_to_matrix(quaternion_xyzw: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix of a quaternion ``[x, y, z, w]``; the quaternion is normalised first."""
    q = np.asarray(quaternion_xyzw, dtype=np.float64).reshape(4)
    norm = np.linalg.norm(q)
    if not np.isfinite(norm) or norm < 1e-12:
        raise ValueError(f"quaternion_xyzw must be a non-zero finite 4-vector, got {q.tolist()}")
    x, y, z, w = q / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quaternion_xyzw(rotation: np.ndarray) -> np.ndarray:
    """Quaternion ``[x, y, z, w]`` (with ``w >= 0``) of a 3x3 rotation matrix (Shepperd's method)."""
    R = np.asarray(rotation, dtype=np.float64)[:3, :3]
    trace = np.trace(R)
    diag = np.diag(R)
    candidates = np.array([trace, *diag])
    k = int(np.argmax(candidates))
    if k == 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    elif k == 1:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif k == 2:
        s = 2.0 * np.sqrt(1.0 - R[0, 0] + R[1, 1] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 - R[0, 0] - R[1, 1] + R[2, 2])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def euler_xyz_to_matrix(rx: float, ry: float, rz: float) -> np.ndarray:
    """``R = Rz(rz) @ Ry(ry) @ Rx(rx)`` (radians): roll about x first, then pitch about y, then yaw about z."""
    cx, sx = np.cos(rx), np.sin(rx)
    cy, sy = np.cos(ry), np.sin(ry)
    cz, sz = np.cos(rz), np.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def matrix_to_euler_xyz(rotation: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_xyz_to_matrix`: ``[rx, ry, rz]`` in radians, with ``ry`` in [-pi/2, pi/2]."""
    R = np.asarray(rotation, dtype=np.float64)[:3, :3]
    ry = -np.arcsin(np.clip(R[2, 0], -1.0, 1.0))
    rx = np.arctan2(R[2, 1], R[2, 2])
    rz = np.arctan2(R[1, 0], R[0, 0])
    return np.array([rx, ry, rz])


def rotation_angle(rotation: np.ndarray) -> float:
    """Geodesic angle (radians, in [0, pi]) of a rotation matrix: its distance from the identity."""
    q = matrix_to_quaternion_xyzw(
        rotation
    )  # 2 atan2(|v|, |w|) stays accurate near 0, where arccos of the trace does not
    return float(2.0 * np.arctan2(np.linalg.norm(q[:3]), abs(q[3])))


def axis_mask(axes: tuple[str, ...]) -> np.ndarray:
    """``(3,)`` float64: 1 for each camera axis (``"x"``, ``"y"``, ``"z"``) in ``axes``, else 0."""
    unknown = set(axes) - set(TRANSLATION_AXES)
    if unknown:
        raise ValueError(f"unknown axes {sorted(unknown)}; expected some of {TRANSLATION_AXES}")
    return np.array([1.0 if axis in axes else 0.0 for axis in TRANSLATION_AXES])


def sample_perturbation(
    rng: np.random.Generator, max_rotation_rad: float, max_translation_m: float,
    translation_axes: tuple[str, ...] = TRANSLATION_AXES,
) -> tuple[np.ndarray, np.ndarray]:
    """Draw ``H = Trans(t) @ R(rx, ry, rz)`` with each angle in ``U(-max_r, max_r)`` and each offset in
    ``U(-max_t, max_t)``, the offsets of the camera axes not in ``translation_axes`` then set to 0 (the draws stay
    the same). Returns ``(H, params)`` where ``params = [tx, ty, tz, rx, ry, rz]`` (m, rad)."""
    angles = rng.uniform(-max_rotation_rad, max_rotation_rad, size=3)
    offsets = rng.uniform(-max_translation_m, max_translation_m, size=3) * axis_mask(translation_axes)
    H = make_transform(euler_xyz_to_matrix(*angles), offsets)
    return H, np.concatenate([offsets, angles])


def transform_error(E: np.ndarray) -> dict[str, np.ndarray | float]:
    """Per-axis reading of a residual transform ``E`` (identity = no error).

    Returns ``translation_m`` (3,), ``rpy_rad`` (3,) and the scalars ``translation_norm_m`` and
    ``rotation_angle_rad`` (geodesic)."""
    E = np.asarray(E, dtype=np.float64)
    t = E[:3, 3].copy()
    return {
        "translation_m": t,
        "rpy_rad": matrix_to_euler_xyz(E[:3, :3]),
        "translation_norm_m": float(np.linalg.norm(t)),
        "rotation_angle_rad": rotation_angle(E[:3, :3]),
    }


def describe_transform(T: np.ndarray) -> dict:
    """A rigid transform as reports and truth files write it: ``matrix`` (4x4 rows), ``translation_m``,
    ``quaternion_xyzw`` and ``rpy_deg`` (roll, pitch, yaw of ``R = Rz Ry Rx``, degrees)."""
    T = np.asarray(T, dtype=np.float64)
    return {
        "matrix": T.tolist(),
        "translation_m": T[:3, 3].tolist(),
        "quaternion_xyzw": matrix_to_quaternion_xyzw(T[:3, :3]).tolist(),
        "rpy_deg": np.rad2deg(matrix_to_euler_xyz(T[:3, :3])).tolist(),
    }


def keep_axes(T: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """``T`` (4x4 or ``(n, 4, 4)``) with the axes not in ``keep`` set to zero.

    ``keep`` is six booleans in the order of the error readings (x, y, z, roll, pitch, yaw): a dropped offset is set
    to 0 in ``T[:3, 3]`` and a dropped angle to 0 among the ``(roll, pitch, yaw)`` of ``R = Rz Ry Rx``, the same
    decomposition :func:`transform_error` reads. Keeping all six returns ``T`` unchanged; keeping none gives the
    identity."""
    keep = np.asarray(keep, dtype=bool)
    if keep.shape != (6,):
        raise ValueError(f"keep must be 6 booleans (x, y, z, roll, pitch, yaw), got shape {keep.shape}")
    T = np.asarray(T, dtype=np.float64)
    batch = T.reshape(-1, 4, 4)
    if keep.all():
        return T.copy()
    out = np.tile(np.eye(4), (len(batch), 1, 1))
    out[:, :3, 3] = batch[:, :3, 3] * keep[:3]
    for i, matrix in enumerate(batch):
        out[i, :3, :3] = euler_xyz_to_matrix(*(matrix_to_euler_xyz(matrix[:3, :3]) * keep[3:]))
    return out.reshape(T.shape)
