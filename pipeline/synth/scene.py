"""Procedural off-road world: terrain with relief, objects along a driven path, textures, sun and sky.

World frame: x east, y north, z up, metres, radians. Transforms follow :mod:`pipeline.core.geometry`
(``T_a_b`` maps frame-b points into frame a).

What is in a scene (all drawn from the ``numpy.random.Generator`` given to :func:`generate_scene`, nothing else):

- **Terrain** (object id 0): an analytic height field
  ``h(x, y) = h0 + gx x + gy y + sum_k A_k sin(w_k . (x, y) + phi_k)``: a tilted plane (random slope direction,
  magnitude up to ``SceneParams.max_plane_slope_deg``) plus a few low-frequency sinusoidal bumps (their summed
  steepest slope capped by ``max_bump_slope_deg``). Being analytic, rays are intersected by marching + regula falsi
  (:mod:`pipeline.synth.raycast`). The vehicle tilts with the ground under its wheels
  (:meth:`Scene.sample_vehicle_pose`) while the ground ahead curves away, so in the sensor frames the ground is
  neither level nor at a fixed height: it cannot stand in for image/depth matching.
- **A driven path** (:class:`Path`): a gently winding line with a dirt road along it, wheel tracks on the road,
  and a band ``road_half_width_m`` kept free of objects (except a few objects deliberately standing on the road
  ahead, which :meth:`Scene.sample_vehicle_pose` keeps away from).
- **Objects** (ids 1, 2, ...), placed densely within ``corridor_half_width_m`` of the path (denser near it) and
  sparsely beyond it, all standing on the terrain: trees (cylindrical trunk + one or two ellipsoidal crowns),
  bushes (ellipsoids at ground level), thin poles (cylinders r 5-15 cm, some with a sign board), boxes and walls
  (boxes rotated about z), people (legs, arms: cylinders; torso: ellipsoid; head: sphere) and rocks. Each object
  is built from primitives (:data:`BOX`, :data:`CYLINDER`, :data:`ELLIPSOID`) that share its object id.
- **Near objects** (``n_near``, none by default): bushes, trees, rocks and poles just beside the road, whose
  road-side reach (:attr:`SceneObject.road_clearance` from their centre) ends ``0 .. near_band_m`` beyond the road
  edge, so that the forward camera's narrow view (38 degrees across on RELLIS-3D) holds content at 3-15 m, as a
  trail's verges do. They are placed after everything else and draw no random number when off, so a scene without
  them is the same, primitive for primitive.
- **Appearance**: every primitive has two albedos (linear RGB) mixed by a procedural texture (value noise, bands,
  stripes, checker, bark) in object-local coordinates with its own period (noise on boxes in face coordinates, on
  round primitives blended over the three coordinate planes so it has no seams), plus a fine multiplicative detail
  noise; the ground mixes grass, dry grass and dirt patches, damp spots, the road and its wheel tracks. The noise
  is value noise: bilinear lookups (``cv2.remap``) in a fixed, band-limited periodic table. Every texture octave
  fades out once it gets finer than the sampling footprint (pixel or beam), so renders show real texture edges,
  not aliasing noise. A NIR factor per surface sets the LiDAR reflectivity (vegetation is bright at 905 nm); some
  poles and signs are retro-reflective.
- **Lighting**: a sun direction with Lambertian shading plus a hemispherical ambient term, a sky gradient with
  faint clouds, and haze (see :mod:`pipeline.synth.sensors`, which renders).
- **Semantic classes**: RELLIS-3D class ids (the dataset's ontology file) per object and per ground point
  (dirt/grass), so label images and ``.label`` files can be written.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property

import cv2
import numpy as np

from pipeline.core.geometry import euler_xyz_to_matrix, make_transform

__all__ = [
    "BOX",
    "CYLINDER",
    "ELLIPSOID",
    "TERRAIN_ID",
    "SKY_ID",
    "RELLIS_CLASS",
    "NEAR_KINDS",
    "SceneParams",
    "Terrain",
    "Path",
    "Primitives",
    "SceneObject",
    "Lighting",
    "Scene",
    "generate_scene",
    "value_noise",
    "fbm",
]

# Primitive kinds.
BOX = 0  # box rotated about z: ``size`` = half extents (hx, hy, hz), ``center`` = box centre
CYLINDER = 1  # vertical cylinder: ``size`` = (r, r, half height), ``center`` = axis midpoint
ELLIPSOID = 2  # ellipsoid rotated about z: ``size`` = semi-axes (rx, ry, rz)

TERRAIN_ID = 0  # object id of the ground
SKY_ID = -1  # object id where nothing was hit

# Texture kinds.
TEX_NOISE, TEX_BANDS, TEX_STRIPES, TEX_CHECKER, TEX_BARK = 0, 1, 2, 3, 4

# RELLIS-3D semantic class ids used by the synthetic world (as the dataset's ontology numbers them).
RELLIS_CLASS = {
    "void": 0,
    "dirt": 1,
    "grass": 3,
    "tree": 4,
    "pole": 5,
    "sky": 7,
    "object": 9,
    "building": 12,
    "person": 17,
    "fence": 18,
    "bush": 19,
    "barrier": 27,
    "rubble": 34,
}


@dataclass(frozen=True)
class SceneParams:
    """Knobs of :func:`generate_scene`. Counts are expected numbers (Poisson) per 100 m of path."""

    # --- the driven path and the area around it
    path_length_m: float = 300.0  # length of the path along its main direction (stations 0 .. path_length_m)
    path_margin_m: float = 60.0  # objects are also placed this far before the start and after the end
    path_wiggle_amplitude_m: tuple[float, float] = (3.0, 18.0)  # range of each of the 2 lateral wiggles' amplitude
    path_wiggle_wavelength_m: tuple[float, float] = (90.0, 260.0)  # range of the wiggles' wavelengths
    min_turn_radius_m: float = 25.0  # the wiggles are scaled down until the curvature radius exceeds this
    road_half_width_m: float = 2.2  # band around the path kept free of objects (the vehicle drives here)
    corridor_half_width_m: float = 28.0  # dense objects within this lateral distance of the path
    background_width_m: float = 45.0  # sparse trees in a band this wide beyond the corridor (tree line)
    near_bias: float = 1.7  # lateral placement |l| = road + (corridor - road) * u**near_bias: > 1 is denser near
    object_gap_m: float = 0.3  # minimum free gap between ground footprints of two objects
    # --- object counts (expected per 100 m of path, corridor zone unless noted)
    n_trees: float = 26.0
    n_bushes: float = 40.0
    n_poles: float = 14.0
    n_boxes: float = 14.0
    n_walls: float = 5.0
    n_people: float = 7.0
    n_rocks: float = 16.0
    n_on_road: float = 2.0  # people and boxes standing on the road itself (kept away from sampled poses)
    n_background_trees: float = 30.0  # trees in the background band
    n_near: float = 0.0  # bushes, trees, rocks, poles just beside the road (see near_band_m), placed last
    near_band_m: float = 1.5  # a near object's road-side reach ends 0 .. near_band_m beyond the road edge
    # --- object sizes
    pole_radius_m: tuple[float, float] = (0.05, 0.15)  # thin poles
    pole_height_m: tuple[float, float] = (2.0, 7.0)
    trunk_radius_m: tuple[float, float] = (0.10, 0.35)
    tree_height_m: tuple[float, float] = (4.0, 14.0)  # ground to crown top
    bush_radius_m: tuple[float, float] = (0.4, 1.6)
    box_size_m: tuple[float, float] = (0.4, 2.5)  # each edge of a box
    wall_length_m: tuple[float, float] = (3.0, 12.0)
    wall_height_m: tuple[float, float] = (0.8, 3.0)
    person_height_m: tuple[float, float] = (1.55, 1.95)
    # --- terrain relief
    max_plane_slope_deg: float = 10.0  # slope of the tilted base plane, uniform in [0, max], random direction
    n_bumps: int = 4  # number of sinusoidal bumps added to the plane
    bump_amplitude_m: tuple[float, float] = (0.15, 1.2)  # amplitude range of each bump
    bump_wavelength_m: tuple[float, float] = (18.0, 70.0)  # wavelength range of the bumps (>= ~15 m: marching step)
    max_bump_slope_deg: float = 9.0  # the bumps are scaled down so their summed steepest slope stays below this
    # --- lighting
    sun_elevation_deg: tuple[float, float] = (22.0, 65.0)  # sun elevation range (azimuth uniform)


# ----------------------------------------------------------------------------------------------- noise


_NOISE_SIZE = 512  # lattice period of value_noise (cells)
_TEXELS_PER_CELL = 2  # the table is band-limited to about 2 texels, so bilinear lookups look smooth
_tables_rng = np.random.default_rng(0x5EED5)
_white = _tables_rng.standard_normal((_NOISE_SIZE * _TEXELS_PER_CELL,) * 2).astype(np.float32)
_pad = 4 * _TEXELS_PER_CELL  # periodic blur: pad by wrapping, blur, crop
_NOISE_TABLE = cv2.GaussianBlur(np.pad(_white, _pad, mode="wrap"), (0, 0), sigmaX=0.5 * _TEXELS_PER_CELL)[
    _pad:-_pad, _pad:-_pad
].copy()
_NOISE_TABLE -= _NOISE_TABLE.mean()
_NOISE_TABLE /= np.float32(2.2 * _NOISE_TABLE.std())  # std 0.45: about 97 % of values within [-1, 1]
del _white, _pad
_OCTAVE_ROT = [(np.float32(np.cos(a)), np.float32(np.sin(a))) for a in 0.61 * np.arange(1, 9)]
_OCTAVE_OFF = _tables_rng.uniform(0, _NOISE_SIZE, size=(8, 2)).astype(np.float32)
_REMAP_COLS = 1024  # cv2.remap wants 2-D maps with sides < 32767
_SEED_OFFSETS = _tables_rng.uniform(0, _NOISE_SIZE, size=(4096, 2)).astype(np.float32)


def _seed_offsets(seed: int | np.ndarray) -> tuple:
    """Lattice offsets (x, y) of a seed: float32 scalars for an int seed, float32 arrays for an int array."""
    sd = np.asarray(seed)
    if sd.ndim == 0:
        o = _SEED_OFFSETS[int(sd) & 4095]
        return np.float32(o[0]), np.float32(o[1])
    o = _SEED_OFFSETS[sd.ravel() & 4095]
    return o[:, 0], o[:, 1]


def _remap_table(bx: np.ndarray, by: np.ndarray, n: int, safe: bool) -> np.ndarray:
    """Sample the noise table at the first n lattice coordinates of the padded buffers ``bx, by``."""
    tpc = np.float32(_TEXELS_PER_CELL)
    bx *= tpc
    by *= tpc
    if not safe:  # cv2 converts map coordinates to 16-bit fixed point: wrap large ones first
        size = np.float32(_NOISE_SIZE * _TEXELS_PER_CELL)
        bx -= np.floor(bx / size) * size
        by -= np.floor(by / size) * size
    rows = bx.size // _REMAP_COLS
    out = cv2.remap(_NOISE_TABLE, bx.reshape(rows, _REMAP_COLS), by.reshape(rows, _REMAP_COLS), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_WRAP)
    return out.reshape(-1)[:n]


def _buffers(n: int) -> tuple[np.ndarray, np.ndarray]:
    total = -(-n // _REMAP_COLS) * _REMAP_COLS
    bx = np.empty(total, dtype=np.float32)
    by = np.empty(total, dtype=np.float32)
    bx[n:] = 0.0
    by[n:] = 0.0
    return bx, by


def value_noise(x: np.ndarray, y: np.ndarray, seed: int | np.ndarray = 0) -> np.ndarray:
    """Smooth 2-D value noise in about [-1, 1] on a unit lattice (period 512 cells); float32 in and out.

    Bilinear lookups (``cv2.remap``, wrapping) in a fixed periodic table of band-limited random values
    (2 texels per lattice cell). ``seed`` (int or
    an int array broadcasting with x) shifts the lattice so different surfaces differ."""
    x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float32), np.asarray(y, dtype=np.float32))
    shape = x.shape
    n = x.size
    if n == 0:
        return np.zeros(shape, dtype=np.float32)
    ox, oy = _seed_offsets(seed if np.ndim(seed) == 0 else np.broadcast_to(seed, shape))
    bx, by = _buffers(n)
    np.add(x.ravel(), ox, out=bx[:n])
    np.add(y.ravel(), oy, out=by[:n])
    safe = max(-bx.min(), bx.max(), -by.min(), by.max()) * _TEXELS_PER_CELL < 30000.0
    return _remap_table(bx, by, n, safe).reshape(shape)


def _aa_weight(cell: float | np.ndarray, footprint: float | np.ndarray) -> np.ndarray | float:
    """1 for features of size ``cell`` at least 3 footprints wide, fading to 0 at 1 footprint (anti-aliasing)."""
    with np.errstate(divide="ignore"):
        return np.clip((cell / np.maximum(footprint, 1e-9) - 1.0) * 0.5, 0.0, 1.0)


def fbm(
    x: np.ndarray,
    y: np.ndarray,
    cell: float | np.ndarray,
    footprint: float | np.ndarray,
    octaves: int,
    seed: int | np.ndarray = 0,
    gain: float = 0.55,
) -> np.ndarray:
    """Fractal value noise, about [-1, 1]: octave k has lattice cell ``cell / 2**k`` and weight ``gain**k``.

    Octaves finer than the sampling ``footprint`` (metres, scalar or per sample) fade out; the normalisation
    does not change with the fade, so far surfaces get smoother, not brighter. x, y: 1-D float32 arrays."""
    x = np.asarray(x, dtype=np.float32).ravel()
    y = np.asarray(y, dtype=np.float32).ravel()
    n = x.size
    total = np.zeros(n, dtype=np.float32)
    if n == 0:
        return total
    ox, oy = _seed_offsets(seed)
    bx, by = _buffers(n)
    inv0 = np.float32(1.0) / np.asarray(cell, dtype=np.float32)
    reach = max(float(np.abs(x).max()), float(np.abs(y).max())) * 1.5 * float(np.max(inv0)) * 2.0 ** (octaves - 1)
    safe = (reach + 2 * _NOISE_SIZE) * _TEXELS_PER_CELL < 30000.0
    tmp = np.empty(n, dtype=np.float32)
    # anti-aliasing weight of an octave with cell c: clip((c / footprint - 1) / 2, 0, 1) = clip(c h - 0.5)
    h = np.float32(0.5) / np.maximum(np.asarray(footprint, dtype=np.float32), np.float32(1e-9))
    cell0 = np.asarray(cell, dtype=np.float32)
    norm = 0.0
    amp = 1.0
    for k in range(octaves):
        scale = inv0 * np.float32(2.0**k)  # 1 / cell of this octave
        w = cell0 * np.float32(0.5**k) * h
        w -= np.float32(0.5)
        w = np.clip(w, 0.0, 1.0, out=w) if np.ndim(w) else float(min(max(w, 0.0), 1.0))
        norm += amp
        if np.max(w) > 0.0:
            cr, sr = _OCTAVE_ROT[k]
            sub = None
            if np.ndim(w):
                live = np.flatnonzero(w)
                if live.size < 0.6 * n:  # fine octaves matter only where the footprint resolves them
                    sub = live
            if sub is None:
                xs, ys, sc, m = x, y, scale, n
                oxs, oys = ox, oy
            else:
                xs, ys, m = x[sub], y[sub], sub.size
                sc = scale if np.ndim(scale) == 0 else scale[sub]
                oxs = ox if np.ndim(ox) == 0 else ox[sub]
                oys = oy if np.ndim(oy) == 0 else oy[sub]
                bx, by = _buffers(m)
                tmp = np.empty(m, dtype=np.float32)
            bxn, byn, tm = bx[:m], by[:m], tmp[:m]
            np.multiply(xs, cr * sc, out=bxn)
            np.multiply(ys, sr * sc, out=tm)
            bxn -= tm
            bxn += oxs + _OCTAVE_OFF[k, 0]
            np.multiply(xs, sr * sc, out=byn)
            np.multiply(ys, cr * sc, out=tm)
            byn += tm
            byn += oys + _OCTAVE_OFF[k, 1]
            v = _remap_table(bx, by, m, safe)
            if np.ndim(w) == 0:
                total += np.float32(amp * w) * v
            elif sub is None:
                v *= w
                v *= np.float32(amp)
                total += v
            else:
                v *= w[sub]
                v *= np.float32(amp)
                total[sub] += v
        amp *= gain
    total *= np.float32(1.0 / norm)
    return total


def _smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _luminance(rgb: np.ndarray) -> np.ndarray:
    return (np.float32(0.2126) * rgb[:, 0] + np.float32(0.7152) * rgb[:, 1] + np.float32(0.0722) * rgb[:, 2]).astype(
        np.float32)


# ----------------------------------------------------------------------------------------------- terrain


@dataclass(frozen=True, eq=False)
class Terrain:
    """Analytic ground ``h(x, y) = base_height + gradient . (x, y) + sum_k A_k sin(w_k . (x, y) + phi_k)``."""

    base_height: float
    gradient: np.ndarray  # (2,) dz/dx, dz/dy of the tilted plane
    bump_amplitude: np.ndarray  # (K,) metres
    bump_wavevector: np.ndarray  # (K, 2) rad/m
    bump_phase: np.ndarray  # (K,) rad
    # appearance (linear RGB albedos)
    grass_albedo: np.ndarray
    dry_grass_albedo: np.ndarray
    dirt_albedo: np.ndarray
    track_albedo: np.ndarray
    patch_cell_m: float  # lattice cell of the grass/dirt patches
    seed: int

    @property
    def bump_bound(self) -> float:
        """``sum |A_k|``: the bumps never move the surface further than this from the plane."""
        return float(np.abs(self.bump_amplitude).sum())

    @property
    def min_wavelength(self) -> float:
        """Shortest bump wavelength (m); ``inf`` without bumps."""
        k = np.linalg.norm(self.bump_wavevector, axis=1) if len(self.bump_amplitude) else np.zeros(0)
        return float(2 * np.pi / k.max()) if k.size and k.max() > 0 else float("inf")

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Terrain height at ``(x, y)`` (broadcasting arrays, float64)."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        h = self.base_height + self.gradient[0] * x + self.gradient[1] * y
        for A, (wx, wy), ph in zip(self.bump_amplitude, self.bump_wavevector, self.bump_phase):
            h = h + A * np.sin(wx * x + wy * y + ph)
        return h

    def slope(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(dh/dx, dh/dy)`` at ``(x, y)``."""
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        gx = np.full(np.broadcast(x, y).shape, self.gradient[0])
        gy = np.full(gx.shape, self.gradient[1])
        for A, (wx, wy), ph in zip(self.bump_amplitude, self.bump_wavevector, self.bump_phase):
            c = A * np.cos(wx * x + wy * y + ph)
            gx = gx + c * wx
            gy = gy + c * wy
        return gx, gy

    def normal(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Upward unit normal ``(..., 3)`` at ``(x, y)``."""
        gx, gy = self.slope(x, y)
        n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)


# ----------------------------------------------------------------------------------------------- path


@dataclass(frozen=True, eq=False)
class Path:
    """The driven path: ``P(a) = origin + a u + g(a) v`` with ``u`` the main direction (``heading``), ``v`` its
    left normal and ``g(a) = sum_j A_j sin(k_j a + phi_j)``. ``a`` is the *station*: the distance along ``u``
    (not the arc length; the two differ by at most a few per cent for the default wiggles)."""

    origin: np.ndarray  # (2,) world xy of station 0
    heading: float  # direction of u, radians from +x (east) counter-clockwise
    length: float  # stations run 0 .. length
    wiggle_amplitude: np.ndarray  # (J,)
    wiggle_wavenumber: np.ndarray  # (J,) rad/m
    wiggle_phase: np.ndarray  # (J,)

    @property
    def u(self) -> np.ndarray:
        return np.array([np.cos(self.heading), np.sin(self.heading)])

    @property
    def v(self) -> np.ndarray:
        return np.array([-np.sin(self.heading), np.cos(self.heading)])

    def _g(self, a: np.ndarray) -> np.ndarray:
        a = np.asarray(a, dtype=np.float64)
        g = np.zeros_like(a)
        for A, k, ph in zip(self.wiggle_amplitude, self.wiggle_wavenumber, self.wiggle_phase):
            g = g + A * np.sin(k * a + ph)
        return g

    def _dg(self, a: np.ndarray) -> np.ndarray:
        a = np.asarray(a, dtype=np.float64)
        d = np.zeros_like(a)
        for A, k, ph in zip(self.wiggle_amplitude, self.wiggle_wavenumber, self.wiggle_phase):
            d = d + A * k * np.cos(k * a + ph)
        return d

    def point(self, station: np.ndarray) -> np.ndarray:
        """World xy ``(..., 2)`` of the path at ``station``."""
        a = np.asarray(station, dtype=np.float64)
        g = self._g(a)
        return self.origin + a[..., None] * self.u + g[..., None] * self.v

    def heading_at(self, station: np.ndarray) -> np.ndarray:
        """Direction of travel (radians from +x, counter-clockwise) at ``station``."""
        return self.heading + np.arctan(self._dg(station))

    def left_normal(self, station: np.ndarray) -> np.ndarray:
        """Unit left normal ``(..., 2)`` of the path at ``station``."""
        h = self.heading_at(station)
        return np.stack([-np.sin(h), np.cos(h)], axis=-1)

    def lateral(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Signed lateral offset (left positive, metres) of world points from the path (first-order distance)."""
        dx = np.asarray(x, dtype=np.float64) - self.origin[0]
        dy = np.asarray(y, dtype=np.float64) - self.origin[1]
        u, v = self.u, self.v
        a = dx * u[0] + dy * u[1]
        b = dx * v[0] + dy * v[1]
        return (b - self._g(a)) / np.sqrt(1.0 + self._dg(a) ** 2)


# ----------------------------------------------------------------------------------------------- objects


@dataclass(frozen=True, eq=False)
class Primitives:
    """All primitives of a scene as parallel arrays (P rows). See :data:`BOX`, :data:`CYLINDER`, :data:`ELLIPSOID`."""

    kind: np.ndarray  # (P,) int8
    center: np.ndarray  # (P, 3) float64, world
    size: np.ndarray  # (P, 3) float64: half extents / (r, r, half height) / semi-axes
    yaw: np.ndarray  # (P,) float64, rotation about world z
    object_id: np.ndarray  # (P,) int32 (>= 1)
    class_id: np.ndarray  # (P,) uint8, RELLIS-3D class
    albedo: np.ndarray  # (P, 3) float32 linear RGB, texture value 0
    albedo2: np.ndarray  # (P, 3) float32 linear RGB, texture value 1
    tex_kind: np.ndarray  # (P,) int8 TEX_*
    tex_period: np.ndarray  # (P,) float32 metres (stripe period / noise cell)
    tex_seed: np.ndarray  # (P,) int32
    detail: np.ndarray  # (P,) float32 amplitude of the fine multiplicative detail noise
    nir: np.ndarray  # (P,) float32 LiDAR reflectivity = luminance(albedo) * nir (> 1/lum: retro-reflective)

    def __len__(self) -> int:
        return int(self.kind.shape[0])

    @cached_property
    def cos_yaw(self) -> np.ndarray:
        return np.cos(self.yaw)

    @cached_property
    def sin_yaw(self) -> np.ndarray:
        return np.sin(self.yaw)

    @cached_property
    def cos_yaw32(self) -> np.ndarray:
        return self.cos_yaw.astype(np.float32)

    @cached_property
    def sin_yaw32(self) -> np.ndarray:
        return self.sin_yaw.astype(np.float32)

    @cached_property
    def size32(self) -> np.ndarray:
        return self.size.astype(np.float32)

    @cached_property
    def inv_size32(self) -> np.ndarray:
        return (1.0 / self.size).astype(np.float32)

    @cached_property
    def size32_cols(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return tuple(np.ascontiguousarray(self.size[:, k], dtype=np.float32) for k in range(3))

    @cached_property
    def inv_size32_cols(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return tuple(np.ascontiguousarray(1.0 / self.size[:, k], dtype=np.float32) for k in range(3))

    @cached_property
    def _bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        sx, sy, sz = self.size[:, 0], self.size[:, 1], self.size[:, 2]
        radius = np.where(self.kind == BOX, np.hypot(sx, sy), np.maximum(sx, sy))
        return self.center[:, :2].copy(), radius, self.center[:, 2] - sz, self.center[:, 2] + sz

    def bounds(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Bounding vertical cylinders: ``(center_xy (P, 2), radius (P,), z_min (P,), z_max (P,))``."""
        return self._bounds


@dataclass(frozen=True, eq=False)
class SceneObject:
    """One object: an id, a kind, its RELLIS class, where it stands and which primitives make it."""

    object_id: int  # >= 1
    kind: str  # "tree", "bush", "pole", "box", "wall", "person", "rock"
    class_id: int  # RELLIS-3D class id
    position: np.ndarray  # (3,) world: footprint centre at terrain height
    radius: float  # ground footprint radius (m)
    height: float  # top above the terrain (m)
    primitives: slice  # rows of Scene.primitives
    road_clearance: float = 0.0  # how far its low parts (footprint, a crown below 3.2 m) reach from position (m)


@dataclass(frozen=True, eq=False)
class Lighting:
    """Sun, ambient and sky (linear RGB radiance units; the camera applies exposure and gamma)."""

    sun_direction: np.ndarray  # (3,) unit vector from the scene towards the sun
    sun_irradiance: np.ndarray  # (3,) RGB
    ambient: np.ndarray  # (3,) RGB sky light on an upward surface
    sky_horizon: np.ndarray  # (3,) RGB sky radiance at the horizon (also the haze colour)
    sky_zenith: np.ndarray  # (3,) RGB sky radiance overhead
    haze_distance_m: float  # e-folding distance of the haze
    cloud_cover: float  # 0 .. 1 strength of the faint clouds
    seed: int


@dataclass(frozen=True, eq=False)
class Scene:
    """A generated world. Use :meth:`sample_vehicle_pose` (or :attr:`path`) to put a vehicle in it."""

    params: SceneParams
    terrain: Terrain
    path: Path
    primitives: Primitives
    objects: tuple[SceneObject, ...]
    lighting: Lighting

    # ---------------------------------------------------------------- geometry queries
    def terrain_height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground height at world ``(x, y)`` (vectorised)."""
        return self.terrain.height(x, y)

    def terrain_normal(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Upward unit ground normal ``(..., 3)`` at world ``(x, y)`` (vectorised)."""
        return self.terrain.normal(x, y)

    @property
    def object_positions(self) -> np.ndarray:
        """``(n_objects, 3)`` footprint centres."""
        return np.array([o.position for o in self.objects]).reshape(-1, 3)

    @property
    def object_radii(self) -> np.ndarray:
        return np.array([o.radius for o in self.objects], dtype=np.float64)

    def objects_near(self, position: np.ndarray, radius: float) -> list[SceneObject]:
        """Objects whose ground footprint comes within ``radius`` (horizontal distance) of ``position`` (xy or xyz)."""
        if not self.objects:
            return []
        p = np.asarray(position, dtype=np.float64).reshape(-1)[:2]
        d = np.linalg.norm(self.object_positions[:, :2] - p, axis=1) - self.object_radii
        return [self.objects[i] for i in np.flatnonzero(d < radius)]

    def pose_is_clear(self, position: np.ndarray, clearance_m: float = 2.5) -> bool:
        """True when no object footprint is within ``clearance_m`` of ``position`` (xy)."""
        return not self.objects_near(position, clearance_m)

    def sample_vehicle_pose(
        self,
        rng: np.random.Generator,
        station: float | None = None,
        lateral_sigma_m: float = 0.4,
        yaw_sigma_rad: float = 0.04,
        clearance_m: float = 2.5,
        wheelbase_m: float = 2.0,
        track_m: float = 1.6,
        max_tries: int = 200,
    ) -> np.ndarray:
        """``T_world_base`` of a vehicle on the road: base frame x forward, y left, z up, origin on the ground
        under the vehicle centre.

        The station is uniform over the path unless given; the vehicle is offset laterally by
        ``N(0, lateral_sigma_m)`` (kept on the road), yawed by ``N(0, yaw_sigma_rad)`` from the path heading, and
        pitched/rolled to the terrain under its four wheels. Poses with an object footprint within
        ``clearance_m`` are rejected (a fixed ``station`` then moves forward in 1 m steps)."""
        hw = self.params.road_half_width_m
        for attempt in range(max_tries):
            if station is None:
                a = float(rng.uniform(0.0, self.path.length))
            else:
                a = float(station) + attempt
            lat = float(np.clip(rng.normal(0.0, lateral_sigma_m), -0.6 * hw, 0.6 * hw))
            xy = self.path.point(a) + lat * self.path.left_normal(a)
            if self.pose_is_clear(xy, clearance_m):
                break
        else:
            raise RuntimeError("sample_vehicle_pose: no clear pose found on the path")
        yaw = float(self.path.heading_at(a) + rng.normal(0.0, yaw_sigma_rad))
        fwd = np.array([np.cos(yaw), np.sin(yaw)])
        left = np.array([-fwd[1], fwd[0]])
        corners = np.array(
            [xy + sf * 0.5 * wheelbase_m * fwd + sl * 0.5 * track_m * left for sf in (1, -1) for sl in (1, -1)]
        )
        h = self.terrain.height(corners[:, 0], corners[:, 1])  # FL, FR, RL, RR
        pitch = -np.arctan2(0.5 * (h[0] + h[1]) - 0.5 * (h[2] + h[3]), wheelbase_m)
        roll = np.arctan2(0.5 * (h[0] + h[2]) - 0.5 * (h[1] + h[3]), track_m)
        z = float(h.mean())
        return make_transform(euler_xyz_to_matrix(roll, pitch, yaw), [xy[0], xy[1], z])

    # ---------------------------------------------------------------- appearance
    def terrain_surface(
        self, points: np.ndarray, footprint: np.ndarray | float, coarse: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ground appearance at world ``points (n, 3)``: ``(albedo (n, 3) float32, reflectivity (n,) float32,
        class_id (n,) uint8)``. ``footprint``: sampling footprint in metres (texture anti-aliasing).
        ``coarse``: only grass/dirt patches, the road and its tracks (LiDAR reflectivity); the class is the same."""
        T = self.terrain
        x = points[:, 0].astype(np.float32)
        y = points[:, 1].astype(np.float32)
        fp = np.asarray(footprint, dtype=np.float32)
        lat = np.abs(self.path.lateral(points[:, 0], points[:, 1])).astype(np.float32)
        patch = fbm(x, y, T.patch_cell_m, fp, 2 if coarse else 3, T.seed)
        dirt_w = _smoothstep(0.08, 0.38, patch)
        # road edge wobble and track waviness
        small = np.zeros_like(x) if coarse else fbm(x, y, 2.0, fp, 1, T.seed + 5)
        road_w = 1.0 - _smoothstep(self.params.road_half_width_m - 0.6, self.params.road_half_width_m + 0.9, lat)
        road_w *= 0.75 + 0.25 * small
        dirt_w = np.maximum(dirt_w, road_w)
        moist = np.zeros_like(x) if coarse else fbm(x, y, 3.1 * T.patch_cell_m, fp, 2, T.seed + 11)
        dry_w = _smoothstep(-0.35, 0.35, moist)
        grass = T.grass_albedo + dry_w[:, None] * (T.dry_grass_albedo - T.grass_albedo)
        albedo = grass + dirt_w[:, None] * (T.dirt_albedo - grass)
        wet = _smoothstep(-0.45, -0.25, -moist)  # damp soil / dense grass where it is least dry
        albedo *= (1.0 - 0.35 * wet)[:, None]
        if not coarse:
            # fine detail: clumps of grass, pebbles (0.8 m down to 5 cm lattice cells, faded by the footprint)
            detail = fbm(x, y, 0.8, fp, 5, T.seed + 23, gain=0.7)
            albedo *= (1.0 + 1.2 * detail)[:, None]
        # two wheel tracks 1.6 m apart along the path, slightly wavy
        wob = 0.15 * small
        track = np.exp(-(((lat + wob) - 0.8) / 0.17) ** 2) * _aa_weight(0.35, fp)
        track *= road_w > 0.3
        albedo += (0.65 * track)[:, None] * (T.track_albedo - albedo)
        albedo = np.clip(albedo, 0.005, 0.95).astype(np.float32)
        dirtiness = np.maximum(dirt_w, track)
        nir = (2.6 + dirtiness * (1.25 - 2.6)).astype(np.float32)
        reflectivity = np.clip(_luminance(albedo) * nir, 0.0, 1.0).astype(np.float32)
        cls = np.where(dirtiness > 0.5, RELLIS_CLASS["dirt"], RELLIS_CLASS["grass"]).astype(np.uint8)
        return albedo, reflectivity, cls

    def primitive_surface(
        self, prim: np.ndarray, points: np.ndarray, normals: np.ndarray, footprint: np.ndarray | float,
        coarse: bool = False,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Object appearance at world ``points (n, 3)`` with ``normals`` on primitives ``prim (n,)``:
        ``(albedo (n, 3) float32, reflectivity (n,) float32)``. ``coarse``: the primitive's mean albedo, no
        pattern (LiDAR reflectivity by material)."""
        P = self.primitives
        n = prim.shape[0]
        if coarse:  # the mean of the two albedos: LiDAR reflectivity by material, without the pattern
            albedo = (np.float32(0.5) * (P.albedo[prim] + P.albedo2[prim])).astype(np.float32)
            return albedo, (_luminance(albedo) * P.nir[prim]).astype(np.float32)
        fp = np.broadcast_to(np.asarray(footprint, dtype=np.float32), (n,))
        q = (points - P.center[prim]).astype(np.float32)
        cy = P.cos_yaw[prim].astype(np.float32)
        sy = P.sin_yaw[prim].astype(np.float32)
        ql = np.stack([cy * q[:, 0] + sy * q[:, 1], -sy * q[:, 0] + cy * q[:, 1], q[:, 2]], axis=1)
        nf = normals.astype(np.float32)
        nl = np.stack([cy * nf[:, 0] + sy * nf[:, 1], -sy * nf[:, 0] + cy * nf[:, 1], nf[:, 2]], axis=1)
        period = P.tex_period[prim]
        seed = P.tex_seed[prim]
        tex = P.tex_kind[prim]
        kind = P.kind[prim]
        m = np.full(n, 0.5, dtype=np.float32)

        # stripe / checker phases: flat faces use face coordinates, round surfaces the angle around the axis
        need_phase = (tex == TEX_BANDS) | (tex == TEX_STRIPES) | (tex == TEX_CHECKER)
        if np.any(need_phase):
            i = np.flatnonzero(need_phase)
            two_pi_p = (2 * np.pi / period[i]).astype(np.float32)
            qi, ni = ql[i], np.abs(nl[i])
            axis = np.argmax(ni, axis=1)
            u = np.where(axis == 0, qi[:, 1], qi[:, 0])
            v = np.where(axis == 2, qi[:, 1], qi[:, 2])
            phu = u * two_pi_p
            phv = v * two_pi_p
            round_ = kind[i] != BOX
            if np.any(round_):
                r = P.size[prim[i[round_]], :2].mean(axis=1)
                cycles = np.maximum(1.0, np.round(2 * np.pi * r / period[i[round_]]))
                theta = np.arctan2(qi[round_, 1], qi[round_, 0])
                phu[round_] = (cycles * theta).astype(np.float32)
                phv[round_] = qi[round_, 2] * two_pi_p[round_]
            w = _aa_weight(period[i], 3.0 * fp[i])  # square-ish waves: keep 3 px per period
            t = tex[i]
            wave = np.where(t == TEX_BANDS, np.sin(phv),
                            np.where(t == TEX_STRIPES, np.sin(phu), np.sin(phu) * np.sin(phv)))
            sharp = np.float32(2.5)
            m[i] = 0.5 + 0.5 * w * np.tanh(sharp * wave) / np.tanh(sharp)

        need_noise = (tex == TEX_NOISE) | (tex == TEX_BARK)
        if np.any(need_noise):
            i = np.flatnonzero(need_noise)
            cell = period[i]
            qi = ql[i]
            bark = tex[i] == TEX_BARK
            zscale = np.where(bark, np.float32(0.2), np.float32(1.0))  # bark: long vertical streaks
            octaves = 1 if coarse else 2
            # flat faces need only their own plane; round surfaces blend three (coarse mode: dominant plane only)
            flat = np.ones(i.size, dtype=bool) if coarse else kind[i] == BOX
            val = np.empty(i.size, dtype=np.float32)
            if flat.any():
                j = np.flatnonzero(flat)
                qj, nj = qi[j], np.abs(nl[i[j]])
                ax = np.argmax(nj, axis=1)
                fu = np.where(ax == 0, qj[:, 1], qj[:, 0])
                fv = np.where(ax == 2, qj[:, 1], qj[:, 2] * zscale[j])
                inv = np.float32(1.0) / cell[j]
                val[j] = fbm(fu * inv, fv * inv, 1.0, fp[i[j]] * inv, octaves, seed[i[j]] + 1000 * ax)
            if not flat.all():
                j = np.flatnonzero(~flat)
                qj = qi[j]
                # one octave: the fine detail layer below supplies the small scale
                val[j] = _triplanar(qj[:, 0], qj[:, 1], qj[:, 2] * zscale[j], nl[i[j]], cell[j], fp[i[j]], 1,
                                    seed[i[j]]) * np.float32(1.3)
            m[i] = np.clip(0.5 + 1.5 * val, 0.0, 1.0)

        a1 = P.albedo[prim]
        a2 = P.albedo2[prim]
        albedo = a1 + m[:, None] * (a2 - a1)
        if not coarse:
            # fine detail on the dominant face plane (the seam where the dominant axis changes is invisible at
            # this scale)
            dom = np.argmax(np.abs(nl), axis=1)
            du = np.where(dom == 0, ql[:, 1], ql[:, 0])
            dv = np.where(dom == 2, ql[:, 1], ql[:, 2])
            detail = fbm(du, dv, 0.09, fp, 1, seed + 17 + 1000 * dom)
            albedo *= (1.0 + P.detail[prim] * detail)[:, None]
        albedo = np.clip(albedo, 0.003, 0.95).astype(np.float32)
        refl = (_luminance(albedo) * P.nir[prim]).astype(np.float32)
        return albedo, refl


def _triplanar(
    x: np.ndarray, y: np.ndarray, z: np.ndarray, n: np.ndarray, cell, footprint, octaves: int, seed
) -> np.ndarray:
    """3-D-looking noise without seams: 2-D fbm on the three coordinate planes, blended by the squared normal.
    ``cell`` and ``footprint`` may be per sample; coordinates are pre-scaled so the octave loop stays scalar."""
    inv = (np.float32(1.0) / np.asarray(cell, dtype=np.float32)).astype(np.float32)
    xs, ys, zs = x * inv, y * inv, z * inv
    fp = np.asarray(footprint, dtype=np.float32) * inv
    w = n * n
    out = w[:, 0] * fbm(ys, zs, 1.0, fp, octaves, seed)
    out += w[:, 1] * fbm(xs, zs, 1.0, fp, octaves, seed + 1000)
    out += w[:, 2] * fbm(xs, ys, 1.0, fp, octaves, seed + 2000)
    return out


# ----------------------------------------------------------------------------------------------- generation


def _make_terrain(rng: np.random.Generator, p: SceneParams) -> Terrain:
    slope = np.tan(np.radians(rng.uniform(0.0, p.max_plane_slope_deg)))
    direction = rng.uniform(0, 2 * np.pi)
    gradient = slope * np.array([np.cos(direction), np.sin(direction)])
    K = int(p.n_bumps)
    amp = rng.uniform(*p.bump_amplitude_m, size=K)
    lam = np.exp(rng.uniform(np.log(p.bump_wavelength_m[0]), np.log(p.bump_wavelength_m[1]), size=K))
    ang = rng.uniform(0, 2 * np.pi, size=K)
    k = 2 * np.pi / lam
    steepest = float(np.sum(amp * k))
    limit = np.tan(np.radians(p.max_bump_slope_deg))
    if steepest > limit:
        amp = amp * (limit / steepest)
    wavevector = np.stack([k * np.cos(ang), k * np.sin(ang)], axis=1)
    phase = rng.uniform(0, 2 * np.pi, size=K)
    green = rng.uniform(0, 1)
    grass = np.array([0.05 + 0.05 * (1 - green), 0.10 + 0.04 * green, 0.03]) * rng.uniform(0.8, 1.2)
    dry = np.array([0.20, 0.17, 0.09]) * rng.uniform(0.75, 1.2)
    dirt = np.array([0.25, 0.18, 0.12]) * rng.uniform(0.7, 1.25)
    track = dirt * rng.uniform(0.45, 0.7)
    return Terrain(
        base_height=0.0,
        gradient=gradient,
        bump_amplitude=amp,
        bump_wavevector=wavevector,
        bump_phase=phase,
        grass_albedo=grass.astype(np.float32),
        dry_grass_albedo=dry.astype(np.float32),
        dirt_albedo=dirt.astype(np.float32),
        track_albedo=track.astype(np.float32),
        patch_cell_m=float(rng.uniform(5.0, 11.0)),
        seed=int(rng.integers(0, 2**20)),
    )


def _make_path(rng: np.random.Generator, p: SceneParams) -> Path:
    J = 2
    amp = rng.uniform(*p.path_wiggle_amplitude_m, size=J)
    k = 2 * np.pi / rng.uniform(*p.path_wiggle_wavelength_m, size=J)
    curvature = float(np.sum(amp * k * k))  # bound on |g''|, i.e. on the curvature
    if curvature > 1.0 / p.min_turn_radius_m:
        amp = amp / (curvature * p.min_turn_radius_m)
    return Path(
        origin=rng.uniform(-20.0, 20.0, size=2),
        heading=float(rng.uniform(0, 2 * np.pi)),
        length=float(p.path_length_m),
        wiggle_amplitude=amp,
        wiggle_wavenumber=k,
        wiggle_phase=rng.uniform(0, 2 * np.pi, size=J),
    )


def _make_lighting(rng: np.random.Generator, p: SceneParams) -> Lighting:
    el = np.radians(rng.uniform(*p.sun_elevation_deg))
    az = rng.uniform(0, 2 * np.pi)
    sun = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    warmth = rng.uniform(0.0, 1.0)
    sun_rgb = np.array([1.0, 0.96 - 0.05 * warmth, 0.90 - 0.12 * warmth]) * rng.uniform(2.6, 3.3)
    ambient = np.array([0.30, 0.36, 0.46]) * rng.uniform(0.8, 1.2)
    horizon = np.array([0.70, 0.76, 0.84]) * rng.uniform(0.9, 1.1)
    zenith = np.array([0.18, 0.32, 0.70]) * rng.uniform(0.8, 1.15)
    return Lighting(
        sun_direction=sun,
        sun_irradiance=sun_rgb.astype(np.float32),
        ambient=ambient.astype(np.float32),
        sky_horizon=horizon.astype(np.float32),
        sky_zenith=zenith.astype(np.float32),
        haze_distance_m=float(rng.uniform(350.0, 900.0)),
        cloud_cover=float(rng.uniform(0.0, 1.0)),
        seed=int(rng.integers(0, 2**20)),
    )


class _Builder:
    """Accumulates primitives and objects during generation."""

    def __init__(self, rng: np.random.Generator, params: SceneParams, terrain: Terrain, path: Path):
        self.rng = rng
        self.p = params
        self.terrain = terrain
        self.path = path
        self.rows: list[tuple] = []
        self.objects: list[SceneObject] = []
        self.footprints_xy: list[np.ndarray] = []
        self.footprints_r: list[float] = []

    # ------------------------------------------------------------ placement
    def _free(self, xy: np.ndarray, r: float) -> bool:
        if not self.footprints_r:
            return True
        d = np.linalg.norm(np.asarray(self.footprints_xy) - xy, axis=1) - np.asarray(self.footprints_r)
        return bool(np.all(d >= r + self.p.object_gap_m))

    def place(self, kind: str, zone: str) -> bool:
        """Try to place one object of ``kind`` in ``zone`` ("corridor", "road", "background", "near": its road-side
        reach ``road_clearance`` ends ``U(0, near_band_m)`` beyond the road edge)."""
        rng, p = self.rng, self.p
        shape = _SHAPES[kind](rng, p)
        for _ in range(25):
            a = rng.uniform(-p.path_margin_m, p.path_length_m + p.path_margin_m)
            side = rng.choice([-1.0, 1.0])
            hw = p.road_half_width_m
            if zone == "road":
                lat = rng.uniform(-0.6 * hw, 0.6 * hw)
            elif zone == "corridor":
                lo = hw + shape["road_clearance"]
                if lo >= p.corridor_half_width_m:
                    return False
                lat = side * (lo + (p.corridor_half_width_m - lo) * rng.uniform() ** p.near_bias)
            elif zone == "near":
                lat = side * (hw + shape["road_clearance"] + p.near_band_m * rng.uniform())
            else:
                lo = p.corridor_half_width_m + shape["road_clearance"]
                lat = side * (lo + p.background_width_m * rng.uniform())
            xy = self.path.point(a) + lat * self.path.left_normal(a)
            yaw = float(self.path.heading_at(a) + shape["yaw_offset"](rng))
            if zone != "road" and shape.get("corners") is not None:
                c, s = np.cos(yaw), np.sin(yaw)
                corners = xy + shape["corners"] @ np.array([[c, s], [-s, c]])
                if np.any(np.abs(self.path.lateral(corners[:, 0], corners[:, 1])) < hw + 0.3):
                    continue
            if not self._free(xy, shape["radius"]):
                continue
            self._add(kind, shape, xy, yaw)
            return True
        return False

    def _add(self, kind: str, shape: dict, xy: np.ndarray, yaw: float) -> None:
        ground = float(self.terrain.height(xy[0], xy[1]))
        gx, gy = self.terrain.slope(xy[0], xy[1])
        sink = shape["radius"] * float(np.hypot(gx, gy)) + 0.03  # bury the base so no gap shows on slopes
        base = np.array([xy[0], xy[1], ground - sink])
        object_id = len(self.objects) + 1
        start = len(self.rows)
        for prim in shape["build"](base, yaw, sink):
            self.rows.append((object_id, shape["class_id"], *prim))
        self.objects.append(
            SceneObject(
                object_id=object_id,
                kind=kind,
                class_id=shape["class_id"],
                position=np.array([xy[0], xy[1], ground]),
                radius=float(shape["radius"]),
                height=float(shape["height"]),
                primitives=slice(start, len(self.rows)),
                road_clearance=float(shape["road_clearance"]),
            )
        )
        self.footprints_xy.append(np.asarray(xy, dtype=np.float64))
        self.footprints_r.append(float(shape["radius"]))

    def primitives(self) -> Primitives:
        rows = self.rows
        cols = list(zip(*rows)) if rows else [()] * 13

        def arr(i, dtype, shape=(-1,)):
            return np.asarray(cols[i], dtype=dtype).reshape(shape)

        return Primitives(
            object_id=arr(0, np.int32),
            class_id=arr(1, np.uint8),
            kind=arr(2, np.int8),
            center=arr(3, np.float64, (-1, 3)),
            size=arr(4, np.float64, (-1, 3)),
            yaw=arr(5, np.float64),
            albedo=arr(6, np.float32, (-1, 3)),
            albedo2=arr(7, np.float32, (-1, 3)),
            tex_kind=arr(8, np.int8),
            tex_period=arr(9, np.float32),
            tex_seed=arr(10, np.int32),
            detail=arr(11, np.float32),
            nir=arr(12, np.float32),
        )


def _prim(kind, center, size, yaw, albedo, albedo2, tex, period, seed, detail=0.25, nir=1.0) -> tuple:
    return (kind, np.asarray(center, float), np.asarray(size, float), float(yaw), np.asarray(albedo, float),
            np.asarray(albedo2, float), tex, float(period), int(seed), float(detail), float(nir))


def _jitter(rng: np.random.Generator, rgb, spread: float = 0.2) -> np.ndarray:
    return np.clip(np.asarray(rgb, float) * rng.uniform(1 - spread, 1 + spread, size=3), 0.003, 0.9)


def _shape_tree(rng: np.random.Generator, p: SceneParams, big: bool = False) -> dict:
    height = rng.uniform(*p.tree_height_m) * (1.2 if big else 1.0)
    r_trunk = rng.uniform(*p.trunk_radius_m) * (1.2 if big else 1.0)
    conifer = rng.uniform() < 0.35
    if conifer:
        crown_r = rng.uniform(1.0, 2.2) * (height / 10.0) ** 0.5
        crown_rz = (height - rng.uniform(1.0, 2.5)) / 2.0
    else:
        crown_r = rng.uniform(1.4, 3.2) * (height / 9.0) ** 0.5
        crown_rz = min(rng.uniform(0.35, 0.5) * height, crown_r * 1.4)
    crown_z = height - crown_rz  # crown centre above ground
    green = rng.uniform()
    leaf = _jitter(rng, [0.04 + 0.05 * green, 0.085 + 0.04 * green, 0.03], 0.25)
    leaf2 = leaf * rng.uniform(2.2, 3.2)
    bark = _jitter(rng, [0.11, 0.085, 0.065] if rng.uniform() < 0.8 else [0.35, 0.33, 0.3], 0.25)
    seed = int(rng.integers(0, 2**20))
    second = (not conifer) and rng.uniform() < 0.5
    off = rng.normal(0, 0.45 * crown_r, size=2)
    crown_yaw = rng.uniform(0, np.pi)

    def build(base, yaw, sink):
        x, y, z0 = base
        trunk_top = z0 + sink + crown_z
        prims = [
            _prim(CYLINDER, [x, y, 0.5 * (z0 + trunk_top)], [r_trunk, r_trunk, 0.5 * (trunk_top - z0)], 0.0,
                  bark, bark * 0.45, TEX_BARK, rng.uniform(0.08, 0.16), seed, 0.3, 1.8),
            _prim(ELLIPSOID, [x, y, z0 + sink + crown_z], [crown_r, crown_r * rng.uniform(0.8, 1.0), crown_rz],
                  crown_yaw, leaf, leaf2, TEX_NOISE, rng.uniform(0.25, 0.5), seed + 1, 0.45, 4.5),
        ]
        if second:
            rr = crown_r * rng.uniform(0.5, 0.75)
            prims.append(
                _prim(ELLIPSOID, [x + off[0], y + off[1], z0 + sink + crown_z + rng.uniform(-0.3, 0.6) * crown_rz],
                      [rr, rr, rr * rng.uniform(0.7, 1.0)], 0.0, leaf * 1.1, leaf2, TEX_NOISE, 0.35, seed + 2,
                      0.45, 4.5)
            )
        return prims

    reach = crown_r + (float(np.hypot(*off)) if second else 0.0)
    low_crown = crown_z - crown_rz < 3.2  # a low crown must not overhang the road
    return {
        "radius": r_trunk + 0.3,
        "road_clearance": reach if low_crown else r_trunk + 0.3,
        "height": height,
        "class_id": RELLIS_CLASS["tree"],
        "yaw_offset": lambda g: 0.0,
        "build": build,
    }


def _shape_background_tree(rng: np.random.Generator, p: SceneParams) -> dict:
    return _shape_tree(rng, p, big=True)


def _shape_bush(rng: np.random.Generator, p: SceneParams) -> dict:
    rx = rng.uniform(*p.bush_radius_m)
    ry = rx * rng.uniform(0.6, 1.0)
    rz = rx * rng.uniform(0.45, 0.9)
    green = rng.uniform()
    col = _jitter(rng, [0.05 + 0.06 * (1 - green), 0.09 + 0.03 * green, 0.03], 0.25)
    col2 = col * rng.uniform(2.0, 3.0)
    seed = int(rng.integers(0, 2**20))
    lift = rng.uniform(0.5, 0.75)

    def build(base, yaw, sink):
        x, y, z0 = base
        return [_prim(ELLIPSOID, [x, y, z0 + sink + lift * rz], [rx, ry, rz], yaw, col, col2, TEX_NOISE,
                      rng.uniform(0.15, 0.35), seed, 0.5, 4.0)]

    return {
        "radius": rx,
        "road_clearance": rx,
        "height": (1 + lift) * rz,
        "class_id": RELLIS_CLASS["bush"],
        "yaw_offset": lambda g: g.uniform(0, np.pi),
        "build": build,
    }


def _shape_rock(rng: np.random.Generator, p: SceneParams) -> dict:
    rx = rng.uniform(0.25, 1.0)
    ry = rx * rng.uniform(0.6, 1.0)
    rz = rx * rng.uniform(0.35, 0.8)
    col = _jitter(rng, [0.22, 0.21, 0.19] if rng.uniform() < 0.6 else [0.26, 0.22, 0.17], 0.08) * rng.uniform(0.7, 1.3)
    col2 = col * rng.uniform(0.4, 0.7)
    seed = int(rng.integers(0, 2**20))

    def build(base, yaw, sink):
        x, y, z0 = base
        return [_prim(ELLIPSOID, [x, y, z0 + sink + 0.3 * rz], [rx, ry, rz], yaw, col, col2, TEX_NOISE,
                      rng.uniform(0.1, 0.3), seed, 0.35, 1.1)]

    return {
        "radius": rx,
        "road_clearance": rx,
        "height": 1.3 * rz,
        "class_id": RELLIS_CLASS["rubble"],
        "yaw_offset": lambda g: g.uniform(0, np.pi),
        "build": build,
    }


def _shape_pole(rng: np.random.Generator, p: SceneParams) -> dict:
    r = rng.uniform(*p.pole_radius_m)
    h = rng.uniform(*p.pole_height_m)
    style = rng.integers(0, 3)
    if style == 0:  # wooden
        col, tex, per, nir = _jitter(rng, [0.16, 0.11, 0.07]), TEX_BARK, 0.1, 1.5
        col2 = col * 0.55
    elif style == 1:  # metal
        col, tex, per, nir = _jitter(rng, [0.32, 0.32, 0.33], 0.15), TEX_NOISE, 0.25, 1.2
        col2 = col * 0.7
    else:  # painted bands (marker post)
        col, tex, per, nir = np.array([0.7, 0.7, 0.68]), TEX_BANDS, rng.uniform(0.3, 0.6), 1.3
        col2 = _jitter(rng, [0.55, 0.05, 0.03] if rng.uniform() < 0.6 else [0.04, 0.04, 0.04])
    retro = rng.uniform() < 0.25
    sign = rng.uniform() < 0.35
    sw, sh = rng.uniform(0.35, 0.8), rng.uniform(0.3, 0.6)
    sign_col = _jitter(rng, [[0.6, 0.45, 0.02], [0.03, 0.2, 0.08], [0.6, 0.6, 0.6], [0.5, 0.04, 0.03]][rng.integers(4)])
    seed = int(rng.integers(0, 2**20))

    def build(base, yaw, sink):
        x, y, z0 = base
        top = z0 + sink + h
        prims = [_prim(CYLINDER, [x, y, 0.5 * (z0 + top)], [r, r, 0.5 * (top - z0)], 0.0, col, col2, tex, per,
                       seed, 0.2, 8.0 if retro else nir)]
        if sign:
            c, s = np.cos(yaw), np.sin(yaw)
            d = r + 0.03  # board just in front of the pole, facing along the path
            prims.append(_prim(BOX, [x + d * c, y + d * s, top - 0.5 * sh - 0.05], [0.02, 0.5 * sw, 0.5 * sh], yaw,
                               sign_col, sign_col * 0.3, TEX_BANDS, sh * 0.5, seed + 1, 0.1, 9.0 if retro else 1.2))
        return prims

    return {
        "radius": max(r, 0.5 * sw if sign else r),
        "road_clearance": max(r, 0.5 * sw if sign else r),
        "height": h,
        "class_id": RELLIS_CLASS["pole"],
        "yaw_offset": lambda g: g.choice([np.pi / 2, -np.pi / 2]) + g.normal(0, 0.3),
        "build": build,
    }


_BOX_COLOURS = [
    ([0.30, 0.19, 0.09], TEX_STRIPES, "object"),  # wooden crate (planks)
    ([0.05, 0.11, 0.33], TEX_BANDS, "object"),  # blue plastic / container
    ([0.33, 0.05, 0.035], TEX_STRIPES, "object"),  # red container (ribs)
    ([0.27, 0.27, 0.25], TEX_NOISE, "barrier"),  # concrete block
    ([0.55, 0.18, 0.02], TEX_BANDS, "barrier"),  # orange barrier
    ([0.15, 0.20, 0.10], TEX_CHECKER, "object"),  # olive crates
]


def _shape_box(rng: np.random.Generator, p: SceneParams) -> dict:
    hx, hy = rng.uniform(*p.box_size_m, size=2) / 2
    hz = rng.uniform(p.box_size_m[0], min(p.box_size_m[1], 2.2)) / 2
    base_col, tex, cls = _BOX_COLOURS[rng.integers(len(_BOX_COLOURS))]
    col = _jitter(rng, base_col, 0.25)
    col2 = col * rng.uniform(0.35, 0.6) if rng.uniform() < 0.7 else _jitter(rng, [0.6, 0.6, 0.55])
    period = rng.uniform(0.15, 0.6)
    seed = int(rng.integers(0, 2**20))
    corners = np.array([[hx, hy], [hx, -hy], [-hx, hy], [-hx, -hy]])

    def build(base, yaw, sink):
        x, y, z0 = base
        return [_prim(BOX, [x, y, z0 + hz + sink * 0.5], [hx, hy, hz + sink * 0.5], yaw, col, col2, tex, period,
                      seed, 0.25, 1.2)]

    return {
        "radius": float(np.hypot(hx, hy)),
        "road_clearance": 0.0,
        "corners": corners,
        "height": 2 * hz,
        "class_id": RELLIS_CLASS[cls],
        "yaw_offset": lambda g: g.uniform(0, np.pi),
        "build": build,
    }


def _shape_wall(rng: np.random.Generator, p: SceneParams) -> dict:
    length = rng.uniform(*p.wall_length_m)
    thick = rng.uniform(0.12, 0.4)
    hz = rng.uniform(*p.wall_height_m) / 2
    style = rng.integers(0, 3)
    if style == 0:  # brick / blocks
        col, tex, per, cls = _jitter(rng, [0.30, 0.12, 0.07]), TEX_CHECKER, rng.uniform(0.2, 0.45), "building"
        col2 = col * 0.55
    elif style == 1:  # concrete with joints
        col, tex, per, cls = _jitter(rng, [0.33, 0.33, 0.31], 0.15), TEX_STRIPES, rng.uniform(1.0, 2.5), "barrier"
        col2 = col * 0.55
    else:  # wooden fence planks
        col, tex, per, cls = _jitter(rng, [0.22, 0.15, 0.09]), TEX_STRIPES, rng.uniform(0.15, 0.3), "fence"
        col2 = col * 0.45
    seed = int(rng.integers(0, 2**20))
    hx, hy = length / 2, thick / 2
    corners = np.array([[hx, hy], [hx, -hy], [-hx, hy], [-hx, -hy]])

    def build(base, yaw, sink):
        x, y, z0 = base
        return [_prim(BOX, [x, y, z0 + hz + sink * 0.5], [hx, hy, hz + sink * 0.5], yaw, col, col2, tex, per, seed,
                      0.25, 1.3)]

    return {
        "radius": hx,
        "road_clearance": 0.0,
        "corners": corners,
        "height": 2 * hz,
        "class_id": RELLIS_CLASS[cls],
        "yaw_offset": lambda g: (0.0 if g.uniform() < 0.6 else g.uniform(0, np.pi)) + g.normal(0, 0.15),
        "build": build,
    }


def _shape_person(rng: np.random.Generator, p: SceneParams) -> dict:
    H = rng.uniform(*p.person_height_m)
    shirt = _jitter(rng, [[0.35, 0.04, 0.03], [0.05, 0.1, 0.3], [0.5, 0.5, 0.45], [0.08, 0.15, 0.06],
                          [0.45, 0.25, 0.02], [0.04, 0.04, 0.04]][rng.integers(6)])
    pants = _jitter(rng, [[0.04, 0.05, 0.1], [0.2, 0.17, 0.12], [0.05, 0.05, 0.05]][rng.integers(3)])
    skin = _jitter(rng, [[0.45, 0.28, 0.2], [0.2, 0.11, 0.07], [0.32, 0.2, 0.13]][rng.integers(3)], 0.1)
    seed = int(rng.integers(0, 2**20))
    hip = 0.47 * H
    shoulder_y = 0.2 * H / 1.75

    def build(base, yaw, sink):
        x, y, z0 = base
        g = z0 + sink  # ground under the feet
        c, s = np.cos(yaw), np.sin(yaw)
        left = np.array([-s, c])

        def at(lat):
            return x + lat * left[0], y + lat * left[1]

        prims = []
        for side in (-1, 1):
            lx, ly = at(side * 0.1 * H / 1.75)
            prims.append(_prim(CYLINDER, [lx, ly, 0.5 * (z0 + g + hip)], [0.075, 0.075, 0.5 * (g + hip - z0)], 0.0,
                               pants, pants * 0.6, TEX_NOISE, 0.15, seed, 0.2, 1.3))
            ax, ay = at(side * (shoulder_y + 0.07))
            prims.append(_prim(CYLINDER, [ax, ay, g + 0.61 * H], [0.05, 0.05, 0.16 * H], 0.0, shirt, shirt * 0.6,
                               TEX_NOISE, 0.12, seed + 1, 0.2, 1.3))
        prims.append(_prim(ELLIPSOID, [x, y, g + 0.645 * H], [0.13, shoulder_y, 0.19 * H], yaw, shirt, shirt * 0.55,
                           TEX_NOISE, 0.15, seed + 2, 0.2, 1.3))
        prims.append(_prim(ELLIPSOID, [x, y, g + 0.93 * H], [0.1, 0.09, 0.12], yaw, skin, skin * 0.6, TEX_NOISE,
                           0.08, seed + 3, 0.15, 1.3))
        return prims

    return {
        "radius": shoulder_y + 0.15,
        "road_clearance": shoulder_y + 0.15,
        "height": H,
        "class_id": RELLIS_CLASS["person"],
        "yaw_offset": lambda g: g.uniform(-np.pi, np.pi),
        "build": build,
    }


_SHAPES = {
    "tree": _shape_tree,
    "background_tree": _shape_background_tree,
    "bush": _shape_bush,
    "rock": _shape_rock,
    "pole": _shape_pole,
    "box": _shape_box,
    "wall": _shape_wall,
    "person": _shape_person,
}


NEAR_KINDS = ("bush", "tree", "rock", "pole")  # what stands just beside the road (SceneParams.n_near) ...
NEAR_KIND_WEIGHTS = (0.4, 0.25, 0.2, 0.15)  # ... and how often each kind


def generate_scene(rng: np.random.Generator, params: SceneParams | None = None) -> Scene:
    """Generate a world around a freshly drawn path. Deterministic given the generator's state.

    Objects are dense along the path (where the vehicle drives, so a forward camera sees several of them at
    different depths), sparse in a background band, and absent from the road band except a few deliberately
    placed on it (``n_on_road``); :meth:`Scene.sample_vehicle_pose` keeps the vehicle clear of all of them."""
    p = params if params is not None else SceneParams()
    terrain = _make_terrain(rng, p)
    path = _make_path(rng, p)
    lighting = _make_lighting(rng, p)
    b = _Builder(rng, p, terrain, path)
    per100 = (p.path_length_m + 2 * p.path_margin_m) / 100.0
    plan = [
        ("wall", p.n_walls, "corridor"),
        ("tree", p.n_trees, "corridor"),
        ("box", p.n_boxes, "corridor"),
        ("person", p.n_people, "corridor"),
        ("pole", p.n_poles, "corridor"),
        ("bush", p.n_bushes, "corridor"),
        ("rock", p.n_rocks, "corridor"),
        ("background_tree", p.n_background_trees, "background"),
    ]
    for kind, rate, zone in plan:
        for _ in range(int(rng.poisson(rate * per100))):
            b.place(kind, zone)
    for _ in range(int(rng.poisson(p.n_on_road * per100))):
        b.place("person" if rng.uniform() < 0.5 else "box", "road")
    if p.n_near > 0:  # last, and drawing nothing when off: the scene without them is unchanged
        for _ in range(int(rng.poisson(p.n_near * per100))):
            b.place(NEAR_KINDS[int(rng.choice(len(NEAR_KINDS), p=NEAR_KIND_WEIGHTS))], "near")
    objects = tuple(o if o.kind != "background_tree" else replace(o, kind="tree") for o in b.objects)
    return Scene(params=p, terrain=terrain, path=path, primitives=b.primitives(), objects=objects, lighting=lighting)
