"""Sensor models for the synthetic world: a camera rendered through given pixel rays, and spinning LiDARs.

LiDAR frame and scan order (both models, the sensor's *native* frame): x forward, y left, z up, origin at the
optical centre. Ring ``r`` has elevation ``vertical_angles_deg[r]``; **ring 0 is the top beam**. Column ``c`` of
``columns`` points at azimuth ``-2 pi c / columns`` from +x: column 0 looks along +x and the columns sweep
**clockwise seen from above** (+x, then -y, -x, +y), as the real RELLIS-3D Ouster file does (column 512 of 2048 is
at -90 deg there). Per-beam azimuth offsets of the real sensors and the beam origin offset are not modelled.
Where the sensor is mounted (e.g. RELLIS's Ouster frame has x pointing *backward* relative to the vehicle) is the
caller's ``T_world_lidar``, not a property of the model.

Scan layout follows the real RELLIS-3D ``.bin`` files (float32 x y z intensity rows, as the dataset's sample scans
``000104.bin`` and ``vel000104.bin`` hold them):

- Ouster OS1-64 (``organised=True``): 64 x 2048 = 131,072 rows, column-major (point ``i`` is ring ``i % 64``,
  column ``i // 64``); no-return rows are exact zeros (x, y, z and intensity; the real files sometimes keep a small
  intensity on them). Intensity is in the normalised scale of the real files, [0, 0.012].
- Velodyne VLP-32C (``organised=False``): only returns, in the same column-major order; intensity is
  calibrated reflectivity in integer steps 0-255 stored as float (diffuse targets 0-100, retro-reflectors above).

Timing: ``time_offset_s`` is the column's firing time within the revolution, ``column / columns / rotation_hz``
(0 .. 0.1 s at 10 Hz). The scan is taken from one pose: there is **no motion skew** (the vehicle does not move
during the sweep), so de-skewing is a no-op on these scans.

Returns: a point is returned when its ray hits a surface within ``[min_range_m, max_range_m]``, the surface is
bright enough for the range (``signal >= range_ref_reflectivity * (r / max_range_m)^2`` with the rough-surface
backscatter ``signal = reflectivity * (0.3 + 0.7 cos(incidence))``; intensity is proportional to it), and
it survives a random dropout (``dropout_prob``, plus a probability that rises to 1 at grazing incidence below
``grazing_cos``). Ranges get Gaussian noise of ``range_noise_sigma_m``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from pipeline.core.lidar_beams import OS1_64_ELEVATIONS_DEG, VLP32C_ELEVATIONS_DEG
from pipeline.synth.raycast import cast_rays, occluded, rotate_rows
from pipeline.synth.scene import RELLIS_CLASS, SKY_ID, Scene, fbm

__all__ = [
    "LidarModel",
    "OS1_64",
    "VLP32_ULTRA_PUCK",
    "LIDAR_MODELS",
    "LidarScan",
    "CameraRender",
    "scan_lidar",
    "render_camera",
]


@dataclass(frozen=True)
class LidarModel:
    """A spinning multi-beam LiDAR. See the module docstring for the frame, azimuth and ring conventions."""

    name: str
    vertical_angles_deg: tuple[float, ...]  # elevation per ring, ring 0 = top beam
    columns: int  # firings (columns) per revolution
    max_range_m: float
    range_noise_sigma_m: float  # Gaussian range noise
    dropout_prob: float  # random no-return probability per point
    organised: bool  # True: keep all beams x columns rows, zeros for no-returns (Ouster); False: drop them
    min_range_m: float = 0.5
    rotation_hz: float = 10.0
    beam_divergence_rad: float = 0.003  # beam footprint per metre (texture filtering of the reflectivity)
    range_ref_reflectivity: float = 0.8  # a target this reflective (at normal incidence) is seen out to max_range_m
    grazing_cos: float = 0.05  # below this |cos(incidence)| returns start to drop out, certainly at 0
    intensity_gain: float = 0.02  # intensity of reflectivity * cos(incidence) = 1 at short range
    intensity_max: float = 0.012  # saturation
    intensity_soft_knee: bool = False  # saturate smoothly (max * (1 - exp(-I / max))) instead of clipping
    intensity_integer: bool = False  # round to integer steps (Velodyne)
    intensity_falloff_m: float = 0.0  # > 0: intensity scales with 1 / (1 + (r / falloff)^2) (raw signal, Ouster)
    intensity_noise_rel: float = 0.08  # relative Gaussian noise on the intensity

    @property
    def beams(self) -> int:
        return len(self.vertical_angles_deg)

    @property
    def points_per_scan(self) -> int:
        return self.beams * self.columns

    def directions(self) -> np.ndarray:
        """``(beams * columns, 3)`` float64 unit rays in the LiDAR frame, column-major (row i: ring i % beams,
        column i // beams)."""
        return _directions(self.vertical_angles_deg, self.columns).copy()


@lru_cache(maxsize=8)
def _directions(angles_deg: tuple[float, ...], columns: int) -> np.ndarray:
    el = np.radians(np.asarray(angles_deg, dtype=np.float64))
    az = -2.0 * np.pi * np.arange(columns) / columns
    ce, se = np.cos(el)[None, :], np.sin(el)[None, :]
    d = np.stack([ce * np.cos(az)[:, None], ce * np.sin(az)[:, None], np.broadcast_to(se, (columns, el.size))], -1)
    d = d.reshape(-1, 3)  # (columns, beams) flattened: column-major
    d.setflags(write=False)
    return d


# Ouster OS1-64 (gen 1, as in RELLIS-3D): 64 beams spread uniformly from +17.0 deg (ring 0) to -16.4 deg
# (ring 63), 0.53 deg apart -- the per-ring median elevations of the real RELLIS-3D example scan 000104.bin.
# 2048 columns at 10 Hz, 120 m at 80 % reflectivity (about 40 m at 10 %), range noise ~ 1.5-3 cm.
OS1_64 = LidarModel(
    name="os1",
    vertical_angles_deg=OS1_64_ELEVATIONS_DEG,
    columns=2048,
    max_range_m=120.0,
    range_noise_sigma_m=0.02,
    dropout_prob=0.02,
    organised=True,
    min_range_m=0.8,
    rotation_hz=10.0,
    beam_divergence_rad=0.0023,
    range_ref_reflectivity=0.8,
    intensity_gain=0.022,
    intensity_max=0.012,
    intensity_soft_knee=True,
    intensity_integer=False,
    intensity_falloff_m=35.0,
    intensity_noise_rel=0.1,
)

# Velodyne VLP-32C ("Ultra Puck"): the datasheet's 32 non-uniform elevations, -25 .. +15 deg, densest
# (0.33 deg) around the horizon; matches the histogram of the real RELLIS-3D vel000104.bin. 1800 columns at
# 10 Hz (0.2 deg), 200 m range (about 100 m at 10 % reflectivity), ~3 cm noise, calibrated reflectivity 0-255.
VLP32_ULTRA_PUCK = LidarModel(
    name="vel",
    vertical_angles_deg=VLP32C_ELEVATIONS_DEG,
    columns=1800,
    max_range_m=200.0,
    range_noise_sigma_m=0.03,
    dropout_prob=0.02,
    organised=False,
    min_range_m=1.0,
    rotation_hz=10.0,
    beam_divergence_rad=0.003,
    range_ref_reflectivity=0.4,
    intensity_gain=100.0,
    intensity_max=255.0,
    intensity_integer=True,
    intensity_falloff_m=0.0,
    intensity_noise_rel=0.08,
)

LIDAR_MODELS: dict[str, LidarModel] = {"os1": OS1_64, "vel": VLP32_ULTRA_PUCK}


@dataclass(frozen=True, eq=False)
class LidarScan:
    """One revolution in the LiDAR frame (M rows; organised: M = beams * columns, zeros for no-returns)."""

    points: np.ndarray  # (M, 4) float32: x, y, z (m, LiDAR frame), intensity (sensor scale)
    ring: np.ndarray  # (M,) uint16, 0 = top beam
    column: np.ndarray  # (M,) uint16
    time_offset_s: np.ndarray  # (M,) float32 firing time within the revolution
    object_id: np.ndarray  # (M,) int32 scene object id (0 terrain, -1 no return)
    class_id: np.ndarray  # (M,) uint8 RELLIS-3D class (0 void for no return)
    range_m: np.ndarray  # (M,) float32 measured range (0 for no return)

    @property
    def valid(self) -> np.ndarray:
        """Rows that are returns (for organised scans: not the zero rows)."""
        return self.range_m > 0


@dataclass(frozen=True, eq=False)
class CameraRender:
    """A rendered image and its ground truth."""

    image_bgr: np.ndarray  # (H, W, 3) uint8, OpenCV channel order
    object_id: np.ndarray  # (H, W) int32: 0 terrain, >= 1 objects, -1 sky
    depth: np.ndarray  # (H, W) float32 camera z (m), inf for sky
    class_id: np.ndarray  # (H, W) uint8 RELLIS-3D class (7 sky)


# ----------------------------------------------------------------------------------------------- LiDAR


def scan_lidar(scene: Scene, model: LidarModel, T_world_lidar: np.ndarray, rng: np.random.Generator) -> LidarScan:
    """Simulate one revolution of ``model`` mounted at ``T_world_lidar`` (4x4, maps LiDAR-frame points to world).

    Deterministic given ``rng``'s state (it draws the same number of values whatever the scene)."""
    T = np.asarray(T_world_lidar, dtype=np.float64)
    dirs_l = _directions(model.vertical_angles_deg, model.columns)
    m = dirs_l.shape[0]
    dirs_w = rotate_rows(dirs_l, T[:3, :3])
    hits = cast_rays(scene, T[:3, 3], dirs_w, model.max_range_m, footprint_per_m=model.beam_divergence_rad,
                     shade="coarse")  # no grid shortcut: columns are 0.2 deg apart, crests can hide between
    t = hits.distance
    hit = np.isfinite(t)
    nw = hits.normal
    cos_inc = np.abs(nw[:, 0] * dirs_w[:, 0] + nw[:, 1] * dirs_w[:, 1] + nw[:, 2] * dirs_w[:, 2])
    # rough-surface backscatter (grass, bark, soil are not mirrors of Lambert's law at grazing incidence)
    signal = hits.reflectivity * (np.float32(0.3) + np.float32(0.7) * cos_inc)

    u_drop = rng.uniform(size=m)
    noise_r = rng.normal(0.0, 1.0, size=m).astype(np.float32)
    noise_i = rng.normal(0.0, 1.0, size=m).astype(np.float32)

    with np.errstate(invalid="ignore"):
        detect = hit & (t >= model.min_range_m)
        detect &= signal >= model.range_ref_reflectivity * (np.where(hit, t, 0.0) / model.max_range_m) ** 2
        grazing = np.clip((model.grazing_cos - cos_inc) / model.grazing_cos, 0.0, 1.0)
        detect &= u_drop >= model.dropout_prob + (1.0 - model.dropout_prob) * grazing
    r = np.where(detect, t + np.float32(model.range_noise_sigma_m) * noise_r, 0.0).astype(np.float32)
    detect &= r > 0
    r[~detect] = 0.0

    inten = signal * np.float32(model.intensity_gain)
    if model.intensity_falloff_m > 0:
        inten = inten / (1.0 + (r / np.float32(model.intensity_falloff_m)) ** 2)
    inten = inten * (1.0 + np.float32(model.intensity_noise_rel) * noise_i)
    if model.intensity_soft_knee:
        inten = np.float32(model.intensity_max) * -np.expm1(-np.maximum(inten, 0.0) / np.float32(model.intensity_max))
    inten = np.clip(inten, 0.0, model.intensity_max)
    if model.intensity_integer:
        inten = np.round(inten)
    inten = np.where(detect, inten, 0.0).astype(np.float32)

    points = np.zeros((m, 4), dtype=np.float32)
    points[:, :3] = (dirs_l * r[:, None]).astype(np.float32)
    points[:, 3] = inten
    idx = np.arange(m)
    ring = (idx % model.beams).astype(np.uint16)
    column = (idx // model.beams).astype(np.uint16)
    time_offset = (column.astype(np.float64) / (model.columns * model.rotation_hz)).astype(np.float32)
    object_id = np.where(detect, hits.object_id, SKY_ID).astype(np.int32)
    class_id = np.where(detect, hits.class_id, 0).astype(np.uint8)
    if not model.organised:
        keep = np.flatnonzero(detect)
        points, ring, column, time_offset = points[keep], ring[keep], column[keep], time_offset[keep]
        object_id, class_id, r = object_id[keep], class_id[keep], r[keep]
    return LidarScan(points, ring, column, time_offset, object_id, class_id, r)


# ----------------------------------------------------------------------------------------------- camera


def render_camera(
    scene: Scene,
    pixel_rays: np.ndarray,
    T_world_cam: np.ndarray,
    rng: np.random.Generator | None = None,
    *,
    max_range_m: float = 800.0,
    shadows: bool = True,
    exposure: float = 1.0,
    noise_sigma_dn: float = 1.5,
) -> CameraRender:
    """Render the scene through ``pixel_rays`` (``(H, W, 3)`` unit rays in the camera optical frame, e.g.
    ``PinholeCamera.pixel_grid_rays()``, so lens distortion is exact) from ``T_world_cam`` (4x4).

    Shading: textured albedo x (sun x max(0, n.sun) x shadow + hemispherical ambient), haze towards the horizon
    colour with distance, a sky gradient with faint clouds and a sun glow; then auto exposure (the median
    luminance maps to mid-grey unless that would saturate the horizon sky; times ``exposure``), a soft shoulder, gamma
    1/2.2, sensor noise of standard deviation ``noise_sigma_dn`` (triangular distribution, drawn from ``rng``; a
    fixed seed when ``rng`` is None) and
    8-bit quantisation. ``shadows``: cast shadow rays towards the sun against the objects (terrain self-shadowing
    is not modelled)."""
    rays = np.asarray(pixel_rays)
    if rays.ndim != 3 or rays.shape[2] != 3:
        raise ValueError(f"render_camera: pixel_rays must have shape (H, W, 3), got {rays.shape}")
    H, W, _ = rays.shape
    rng = rng if rng is not None else np.random.default_rng(0)
    T = np.asarray(T_world_cam, dtype=np.float64)
    dc = rays.reshape(-1, 3).astype(np.float32)
    dw = rotate_rows(dc, T[:3, :3])
    pixel_angle = _pixel_angle(rays)
    hits = cast_rays(scene, T[:3, 3], dw, max_range_m, footprint_per_m=pixel_angle, grid_shape=(H, W))
    L = scene.lighting
    hit = hits.hit
    n = dw.shape[0]
    sun = L.sun_direction.astype(np.float32)

    # shading on whole-image 1-D arrays (sky pixels have zero normal/albedo and are overwritten below)
    nrm = hits.normal
    ndl = np.maximum(nrm[:, 0] * sun[0] + nrm[:, 1] * sun[1] + nrm[:, 2] * sun[2], np.float32(0.0))
    lit = np.flatnonzero(ndl > 0)
    if shadows and lit.size:
        origins = hits.point[lit] + 0.03 * nrm[lit].astype(np.float64)
        ndl[lit[occluded(scene, origins, L.sun_direction, 200.0)]] = 0.0
    hemi = np.float32(0.6) + np.float32(0.4) * nrm[:, 2]
    dist = np.where(hit, hits.distance, np.float32(0.0))
    fog = -np.expm1(dist * np.float32(-1.0 / L.haze_distance_m))
    radiance = np.empty((3, n), dtype=np.float32)
    for c in range(3):
        col = radiance[c]
        np.multiply(ndl, L.sun_irradiance[c], out=col)
        col += hemi * L.ambient[c]
        col *= hits.albedo[:, c]
        col += fog * (L.sky_horizon[c] - col)  # haze
    isky = np.flatnonzero(~hit)
    if isky.size:
        radiance[:, isky] = _sky(scene, dw[isky]).T

    # auto exposure: the median luminance of the frame maps to ~0.2 (mid-grey), but no brighter than keeping the
    # horizon sky below saturation (dark, foliage-filled views would otherwise blow the sky out); times ``exposure``
    step = max(1, n // 20000)
    lum = 0.2126 * radiance[0, ::step] + 0.7152 * radiance[1, ::step] + 0.0722 * radiance[2, ::step]
    sky_lum = float(0.2126 * L.sky_horizon[0] + 0.7152 * L.sky_horizon[1] + 0.0722 * L.sky_horizon[2])
    gain = min(0.2 / max(float(np.median(lum)), 1e-4), 0.75 / sky_lum)
    gain = float(exposure * np.clip(gain, 0.25, 4.0))
    # tone curve (soft shoulder x / (1 + 0.3 x), x 1.3, clip, gamma 1/2.2) by a lookup table on x in [0, 16)
    index = radiance.reshape(-1)
    index *= np.float32(gain * _TONE_STEPS)
    np.minimum(index, np.float32(_TONE_LUT.size - 1), out=index)
    srgb = _TONE_LUT[index.astype(np.int32)]
    if noise_sigma_dn > 0:  # triangular noise from two 4-bit uniforms per byte (std 6.52 before scaling)
        b = np.frombuffer(rng.bytes(srgb.size), dtype=np.uint8)
        tri = (b & 15).astype(np.int8) - (b >> 4).astype(np.int8)
        srgb += tri * np.float32(noise_sigma_dn / 6.519)
    np.clip(srgb, 0.0, 255.0, out=srgb)
    srgb += np.float32(0.5)
    planes = srgb.astype(np.uint8).reshape(3, H, W)
    image_bgr = np.empty((H, W, 3), dtype=np.uint8)
    for c in range(3):
        image_bgr[:, :, 2 - c] = planes[c]

    depth = np.where(hit, hits.distance * dc[:, 2], np.inf).astype(np.float32).reshape(H, W)
    class_id = np.where(hit, hits.class_id, RELLIS_CLASS["sky"]).astype(np.uint8).reshape(H, W)
    return CameraRender(image_bgr, hits.object_id.reshape(H, W), depth, class_id)


_TONE_STEPS = 1024  # lookup table entries per unit of exposed linear radiance


def _tone_lut() -> np.ndarray:
    x = (np.arange(16 * _TONE_STEPS, dtype=np.float64) + 0.5) / _TONE_STEPS
    y = x / (1.0 + 0.3 * x)  # soft shoulder instead of hard clipping of bright sky / sunlit surfaces
    return (np.power(np.clip(y * 1.3, 0.0, 1.0), 1.0 / 2.2) * 255.0).astype(np.float32)


_TONE_LUT = _tone_lut()


def _pixel_angle(rays: np.ndarray) -> float:
    """Angle between horizontally adjacent pixel rays at the image centre (radians)."""
    H, W, _ = rays.shape
    if W < 2:
        return 1e-3
    a = rays[H // 2, W // 2 - 1].astype(np.float64)
    b = rays[H // 2, W // 2].astype(np.float64)
    return float(np.arccos(np.clip(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)), -1.0, 1.0)))


def _sky(scene: Scene, d: np.ndarray) -> np.ndarray:
    """Sky radiance along world directions ``d (n, 3)``: horizon-to-zenith gradient, clouds, sun glow."""
    L = scene.lighting
    up = np.clip(d[:, 2], 0.0, 1.0)
    t = up ** np.float32(0.55)
    col = L.sky_horizon[None, :] + t[:, None] * (L.sky_zenith - L.sky_horizon)[None, :]
    if L.cloud_cover > 0:
        z = np.maximum(d[:, 2], np.float32(0.03))
        cx = d[:, 0] / z * np.float32(1500.0)
        cy = d[:, 1] / z * np.float32(1500.0)
        cloud = fbm(cx, cy, 900.0, 0.0, 4, L.seed)
        amount = np.clip((cloud + 0.25 - 0.5 * (1 - L.cloud_cover)) * 1.6, 0.0, 1.0) * np.clip(d[:, 2] * 8, 0, 1)
        white = np.float32(0.95) * L.sky_horizon.max()
        col = col + (amount * L.cloud_cover)[:, None] * (white - col)
    sd = L.sun_direction.astype(np.float32)
    glow = np.maximum(d[:, 0] * sd[0] + d[:, 1] * sd[1] + d[:, 2] * sd[2], 0.0) ** 48
    col = col + (0.4 * glow)[:, None] * L.sun_irradiance[None, :]
    return col.astype(np.float32)
