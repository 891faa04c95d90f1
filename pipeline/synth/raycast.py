"""Vectorised ray casting against a :class:`pipeline.synth.scene.Scene` (numpy, CPU, float32 hot paths).

:func:`cast_rays` returns, per ray, the closest hit within ``max_range`` among the terrain and all primitives,
with the surface normal, ids and the textured albedo at the hit. :func:`occluded` answers "does any object block
this ray" (shadow rays; the terrain is not tested).

How it stays fast:

- **Object culling by binning the rays.** Rays that share an origin (a camera, a LiDAR) are binned by azimuth and
  elevation around that origin; rays that share a direction (shadow rays towards the sun) are binned on the plane
  perpendicular to it. Each primitive's bounding vertical cylinder covers a small window of bins (an exact
  azimuth/elevation box seen from the origin; a "stadium" projected along the shared direction), and only the rays
  in those bins are tested against it. The bins are sorted with a 16-bit radix sort and every (primitive,
  candidate ray) pair is generated without a Python loop over primitives; the ray arrays are gathered in bin order
  so a primitive's candidates are contiguous runs. Rays with neither a common origin nor a common direction fall
  back to a chunked bounding-sphere test against every primitive (slow; meant for small ray sets).
- **Exact primitive tests** per kind, in the primitive's frame, on float32 component arrays: slab test for boxes,
  quadratic for vertical cylinders (plus the cap slab) and ellipsoids. The closest hit per ray is kept with one
  ``np.minimum.at`` on a packed (distance bits, primitive) int64 key.
- **Terrain by marching + regula falsi.** The surface is a plane plus bumps of total amplitude ``B``; a ray can
  only meet it while within ``B`` of the plane, an interval known in closed form (clipped to the closest object
  hit). It is sampled with a step of a sixth of the shortest bump wavelength (at most 64 samples, so the step grows
  for long grazing intervals), in blocks that rays leave once they have found a sign change; the first bracket is
  refined by Illinois regula falsi until the estimate moves less than 1e-5 of the range. The bump phases are linear
  in the ray parameter, so one sample costs one ``sin`` per bump. Without bumps the plane is intersected in closed
  form.
- **Grid coherence** (``grid_shape``, used for camera images): only every 4th row and column of rays is marched;
  the others get the bilinear mix of their 4 coarse neighbours' distances, a narrow bracket around it is verified
  (``f(lo) > 0 >= f(hi)``) and refined by secant steps. Rays whose neighbours disagree (silhouettes, object
  occlusions), grazing rays and failed brackets are marched in full; rays whose whole coarse neighbourhood (3x3
  coarse cells) misses the terrain are misses. On RELLIS-size images this agrees with marching every ray to < 1 cm.

Rays from inside a primitive (which sensor/pose sampling should avoid) report the inside surface they exit
through, with the normal turned towards the ray: a sensor buried in a bush sees bush, not the world behind it.
A ray starting below the ground hits it at distance 0.

Known limitation: a uniform march can step over the thin top of a crest that a ray grazes at long range, so a
few far pixels (beyond ~30 m, a handful per 1920x1200 frame) may see past a crest they should hit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.synth.scene import BOX, CYLINDER, ELLIPSOID, SKY_ID, TERRAIN_ID, Primitives, Scene, Terrain

__all__ = ["Hits", "cast_rays", "occluded", "rotate_rows"]

_EPS = 1e-4  # minimum hit distance (m): avoids self-hits of rays leaving a surface
_PAIR_CHUNK = 1 << 20  # (primitive, ray) pairs tested per chunk
_MARCH_CHUNK = 1 << 21  # terrain samples (rays x steps) evaluated per chunk
_MAX_STEPS = 64


@dataclass(frozen=True, eq=False)
class Hits:
    """Per-ray results of :func:`cast_rays` (N rays). Rays without a hit have ``distance = inf``,
    ``object_id = SKY_ID (-1)``, ``primitive = -1``, ``class_id = 0``, NaN ``point`` and zero normal/albedo."""

    distance: np.ndarray  # (N,) float32 metres along the (unit) ray
    point: np.ndarray  # (N, 3) float64 world
    normal: np.ndarray  # (N, 3) float32 world, facing the ray
    object_id: np.ndarray  # (N,) int32: 0 terrain, >= 1 objects, -1 nothing
    primitive: np.ndarray  # (N,) int32 row in scene.primitives, -1 for terrain / nothing
    class_id: np.ndarray  # (N,) uint8 RELLIS-3D class
    albedo: np.ndarray  # (N, 3) float32 linear RGB with the texture evaluated at the hit
    reflectivity: np.ndarray  # (N,) float32 LiDAR (NIR) reflectivity, > 1 for retro-reflectors

    @property
    def hit(self) -> np.ndarray:
        return np.isfinite(self.distance)


# ----------------------------------------------------------------------------------------------- public API


def rotate_rows(v: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``v @ R.T`` for ``(N, 3)`` rows as float32, by explicit products: no BLAS call (BLAS worker threads keep
    spinning after small products and take CPU from parallel render processes)."""
    v = np.asarray(v, dtype=np.float32)
    R = np.asarray(R, dtype=np.float32)
    out = np.empty((v.shape[0], 3), dtype=np.float32)
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    for k in range(3):
        col = out[:, k]
        np.multiply(x, R[k, 0], out=col)
        col += y * R[k, 1]
        col += z * R[k, 2]
    return out


def _dot_rows(v: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Row-wise ``v . w`` for ``(N, 3)`` rows and a 3-vector ``w`` (no BLAS)."""
    w = np.asarray(w, dtype=v.dtype if v.dtype in (np.float32, np.float64) else np.float64)
    return v[:, 0] * w[0] + v[:, 1] * w[1] + v[:, 2] * w[2]


def cast_rays(
    scene: Scene,
    origins: np.ndarray,
    directions: np.ndarray,
    max_range: float,
    *,
    footprint_per_m: float = 0.0,
    shade: bool | str = True,
    include_terrain: bool = True,
    include_objects: bool = True,
    grid_shape: tuple[int, int] | None = None,
    grid_stride: tuple[int, int] = (4, 4),
) -> Hits:
    """Closest hit of each ray.

    ``origins``: ``(3,)`` (all rays from one point: the fast path for sensors) or ``(N, 3)``; world frame.
    ``directions``: ``(N, 3)`` unit vectors, world frame. ``max_range``: hits farther away are dropped.
    ``footprint_per_m``: the sampling footprint per metre of range (pixel or beam angle, radians); the texture is
    low-pass filtered to it (``footprint = distance * footprint_per_m / max(|cos incidence|, 0.25)``).
    ``shade=False`` skips the texture evaluation (albedo/reflectivity stay zero, class_id too);
    ``shade="coarse"`` evaluates only the large-scale texture layers (enough for LiDAR reflectivity).
    ``grid_shape=(H, W)``: the rays (one origin) are a row-major grid of neighbouring directions (an image, or a
    LiDAR's columns x beams); the terrain intersection then starts most rays from coarse-grid neighbours that are
    ``grid_stride`` rows / columns apart (1: do not interpolate along that axis)."""
    d = np.ascontiguousarray(directions, dtype=np.float32).reshape(-1, 3)  # (N, 3)
    n = d.shape[0]
    o = np.asarray(origins, dtype=np.float64)
    common = o.ndim == 1 or (o.shape[0] > 0 and np.all(o == o[0]))
    if o.ndim == 2 and o.shape[0] != n:
        raise ValueError(f"cast_rays: origins {o.shape} and directions {d.shape} disagree")
    tmax = np.full(n, np.float32(max_range), dtype=np.float32)

    t_obj = np.full(n, np.inf, dtype=np.float32)
    prim = np.full(n, -1, dtype=np.int32)
    if include_objects and len(scene.primitives):
        t_obj, prim = _closest_primitive(scene.primitives, o, d, tmax, common)
    t_ter = np.full(n, np.inf, dtype=np.float32)
    if include_terrain:
        t_ter = _terrain_distance(scene.terrain, o if o.ndim == 1 or not common else o[0], d,
                                  np.minimum(t_obj, tmax), grid_shape, grid_stride)
    on_terrain = t_ter < t_obj
    dist = np.where(on_terrain, t_ter, t_obj).astype(np.float32)
    dist[dist > max_range] = np.inf
    hit = np.isfinite(dist)
    on_terrain &= hit
    on_object = hit & ~on_terrain
    prim = np.where(on_object, prim, -1).astype(np.int32)

    origin_rows = o if o.ndim == 2 else o[None, :]
    point = np.full((n, 3), np.nan)
    point[hit] = (origin_rows if o.ndim == 1 else origin_rows[hit]) + d[hit].astype(np.float64) * dist[hit, None]

    normal = np.zeros((n, 3), dtype=np.float32)
    object_id = np.full(n, SKY_ID, dtype=np.int32)
    object_id[on_terrain] = TERRAIN_ID
    it = np.flatnonzero(on_terrain)
    if it.size:
        normal[it] = _terrain_normals(scene.terrain, point[it, 0], point[it, 1])
    io = np.flatnonzero(on_object)
    if io.size:
        P = scene.primitives
        normal[io] = _primitive_normals(P, prim[io], point[io])
        object_id[io] = P.object_id[prim[io]]
    # face the ray (inside hits of primitives; terrain seen from below)
    ndotd = normal[:, 0] * d[:, 0] + normal[:, 1] * d[:, 1] + normal[:, 2] * d[:, 2]
    flip = ndotd > 0
    normal[flip] *= -1.0

    albedo = np.zeros((n, 3), dtype=np.float32)
    reflectivity = np.zeros(n, dtype=np.float32)
    class_id = np.zeros(n, dtype=np.uint8)
    coarse = shade == "coarse"
    if shade and hit.any():
        with np.errstate(invalid="ignore"):
            cos_inc = np.abs(ndotd)
            footprint = np.where(hit, dist, 0) * np.float32(footprint_per_m) / np.maximum(cos_inc, np.float32(0.25))
        if it.size:
            albedo[it], reflectivity[it], class_id[it] = scene.terrain_surface(point[it], footprint[it], coarse)
        if io.size:
            albedo[io], reflectivity[io] = scene.primitive_surface(prim[io], point[io], normal[io], footprint[io],
                                                                   coarse)
            class_id[io] = scene.primitives.class_id[prim[io]]
    return Hits(dist, point, normal, object_id, prim, class_id, albedo, reflectivity)


def occluded(scene: Scene, origins: np.ndarray, direction: np.ndarray, max_range: float) -> np.ndarray:
    """``(N,)`` bool: does any object (not the terrain) lie on the ray from each origin ``(N, 3)`` along the one
    unit ``direction`` (3,) within ``max_range``? For shadow rays: offset the origins off the surface first."""
    o = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    n = o.shape[0]
    blocked = np.zeros(n, dtype=bool)
    P = scene.primitives
    if n == 0 or not len(P):
        return blocked
    dvec = np.asarray(direction, dtype=np.float64).reshape(3)
    dvec = dvec / np.linalg.norm(dvec)
    order, chunks = _pairs_common_direction(P, o, dvec, max_range)
    ref = o.mean(axis=0)  # float32 coordinates relative to a local reference keep millimetres
    o_sorted = [np.ascontiguousarray(o[order, k] - ref[k], dtype=np.float32) for k in range(3)]
    c_rel = [np.ascontiguousarray(P.center[:, k] - ref[k], dtype=np.float32) for k in range(3)]
    d_loc = _prim_local_dir(P, dvec)  # per primitive
    d_cyl = dvec.astype(np.float32)
    tmax = np.float32(max_range)
    done = np.zeros(n, dtype=bool)  # in sorted order: rays already known to be blocked are skipped
    for kind, pos, prims in chunks:
        alive = ~done[pos]
        if not alive.all():
            pos, prims = pos[alive], prims[alive]
            if pos.size == 0:
                continue
        qx = o_sorted[0][pos] - c_rel[0][prims]
        qy = o_sorted[1][pos] - c_rel[1][prims]
        qz = o_sorted[2][pos] - c_rel[2][prims]
        if kind == CYLINDER:
            ox, oy, oz = qx, qy, qz
            dx, dy, dz = (np.broadcast_to(d_cyl[k], pos.shape) for k in range(3))
        else:
            c, sn = P.cos_yaw32[prims], P.sin_yaw32[prims]
            ox, oy, oz = c * qx + sn * qy, c * qy - sn * qx, qz
            dx, dy, dz = d_loc[0][prims], d_loc[1][prims], d_loc[2][prims]
        t = _KERNELS[kind](P, prims, ox, oy, oz, dx, dy, dz, tmax)
        done[pos[t < np.inf]] = True
    blocked[order[done]] = True
    return blocked


# ----------------------------------------------------------------------------------------------- objects


def _prim_local_point(P: Primitives, point: np.ndarray) -> list[np.ndarray]:
    """``point`` (world) in every primitive's frame (centre origin, rotated by -yaw; cylinders not rotated):
    three float32 arrays (x, y, z) of length P."""
    q = point[None, :] - P.center
    c = np.where(P.kind == CYLINDER, 1.0, P.cos_yaw)
    s = np.where(P.kind == CYLINDER, 0.0, P.sin_yaw)
    return [(c * q[:, 0] + s * q[:, 1]).astype(np.float32), (c * q[:, 1] - s * q[:, 0]).astype(np.float32),
            q[:, 2].astype(np.float32)]


def _prim_local_dir(P: Primitives, direction: np.ndarray) -> list[np.ndarray]:
    """The world ``direction`` in every primitive's frame: three float32 arrays of length P."""
    c, s = P.cos_yaw, P.sin_yaw
    d = direction
    return [(c * d[0] + s * d[1]).astype(np.float32), (c * d[1] - s * d[0]).astype(np.float32),
            np.full(c.shape, d[2], dtype=np.float32)]


def _closest_primitive(
    P: Primitives, o: np.ndarray, d: np.ndarray, tmax: np.ndarray, common: bool
) -> tuple[np.ndarray, np.ndarray]:
    n = d.shape[0]
    sentinel = np.iinfo(np.int64).max
    best = np.full(n, sentinel, dtype=np.int64)
    near_bits = None
    if common:
        origin = o if o.ndim == 1 else o[0]
        order, chunks = _pairs_common_origin(P, origin, d, float(tmax.max()))
        o_loc = _prim_local_point(P, origin)
        # smallest possible hit distance of each primitive (bounding cylinder), as float32 bits: a pair whose ray
        # already holds a nearer hit cannot win and is skipped (occlusion culling, near batches come first)
        bxy, br, bz0, bz1 = P.bounds()
        dh = np.hypot(bxy[:, 0] - origin[0], bxy[:, 1] - origin[1])
        vgap = np.maximum(np.maximum(bz0 - origin[2], origin[2] - bz1), 0.0)
        near = np.hypot(np.maximum(dh - br, 0.0), vgap).astype(np.float32) * np.float32(0.999)
        near_bits = near.view(np.int32).astype(np.int64)
    else:
        order, chunks = _pairs_brute_force(P, o, d, tmax)
    # ray arrays in the order of the grid cells: the pairs of one primitive then gather contiguous runs
    d_sorted = [np.ascontiguousarray(d[order, k]) for k in range(3)]
    tmax_sorted = tmax[order]
    o_sorted = None if common else [o[order, k] for k in range(3)]
    for kind, pos, prims in chunks:
        if near_bits is not None:
            alive = (best[order[pos]] >> 32) > near_bits[prims]
            if not alive.all():
                pos, prims = pos[alive], prims[alive]
                if pos.size == 0:
                    continue
        gx, gy, dz = d_sorted[0][pos], d_sorted[1][pos], d_sorted[2][pos]
        if kind == CYLINDER:
            dx, dy = gx, gy
        else:
            c, sn = P.cos_yaw32[prims], P.sin_yaw32[prims]
            dx = c * gx + sn * gy
            dy = c * gy - sn * gx
        if common:
            ox, oy, oz = o_loc[0][prims], o_loc[1][prims], o_loc[2][prims]
        else:
            q = [(o_sorted[k][pos] - P.center[prims, k]).astype(np.float32) for k in range(3)]
            if kind == CYLINDER:
                ox, oy, oz = q
            else:
                ox, oy, oz = c * q[0] + sn * q[1], c * q[1] - sn * q[0], q[2]
        t = _KERNELS[kind](P, prims, ox, oy, oz, dx, dy, dz, tmax_sorted[pos])
        ok = np.flatnonzero(t < np.inf)
        if ok.size == 0:
            continue
        key = (t[ok].view(np.int32).astype(np.int64) << 32) | prims[ok].astype(np.int64)
        np.minimum.at(best, order[pos[ok]], key)
    found = best != sentinel
    t_out = np.full(n, np.inf, dtype=np.float32)
    prim_out = np.full(n, -1, dtype=np.int32)
    t_out[found] = (best[found] >> 32).astype(np.int32).view(np.float32)
    prim_out[found] = (best[found] & 0xFFFFFFFF).astype(np.int32)
    return t_out, prim_out


def _finish(tnear: np.ndarray, tfar: np.ndarray, tmax) -> np.ndarray:
    """Entry distance, or the exit distance for rays from inside; inf where missed or beyond tmax."""
    t = np.where(tnear > _EPS, tnear, tfar)
    ok = (tnear <= tfar) & (t > _EPS) & (t <= tmax)
    return np.where(ok, t, np.float32(np.inf)).astype(np.float32, copy=False)


# Kernels: (primitive, ray) pairs in the primitive's local frame, as float32 component arrays -> entry distance.


def _box_kernel(P: Primitives, prims, ox, oy, oz, dx, dy, dz, tmax) -> np.ndarray:
    h = P.size32_cols
    with np.errstate(divide="ignore", invalid="ignore"):
        lo = hi = None
        for o_, d_, h_ in ((ox, dx, h[0][prims]), (oy, dy, h[1][prims]), (oz, dz, h[2][prims])):
            inv = np.float32(1.0) / d_
            t1 = (-h_ - o_) * inv
            t2 = (h_ - o_) * inv
            if lo is None:
                lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
            else:
                np.maximum(lo, np.minimum(t1, t2), out=lo)
                np.minimum(hi, np.maximum(t1, t2), out=hi)
        return _finish(lo, hi, tmax)


def _cylinder_kernel(P: Primitives, prims, ox, oy, oz, dx, dy, dz, tmax) -> np.ndarray:
    r = P.size32_cols[0][prims]
    hz = P.size32_cols[2][prims]
    with np.errstate(divide="ignore", invalid="ignore"):
        a = dx * dx + dy * dy
        b = ox * dx + oy * dy
        cc = ox * ox + oy * oy - r * r
        sq = np.sqrt(b * b - a * cc)  # NaN where the line misses: every comparison below is then False
        inv_a = np.float32(1.0) / a
        t0 = (-b - sq) * inv_a
        t1 = (-b + sq) * inv_a
        vertical = a < 1e-12
        if vertical.any():  # straight up/down: inside the infinite cylinder or not
            inside = cc < 0
            t0 = np.where(vertical, np.where(inside, -np.inf, np.inf), t0).astype(np.float32)
            t1 = np.where(vertical, np.where(inside, np.inf, -np.inf), t1).astype(np.float32)
        inv = np.float32(1.0) / dz
        z1 = (-hz - oz) * inv
        z2 = (hz - oz) * inv
        np.maximum(t0, np.minimum(z1, z2), out=t0)
        np.minimum(t1, np.maximum(z1, z2), out=t1)
        return _finish(t0, t1, tmax)


def _ellipsoid_kernel(P: Primitives, prims, ox, oy, oz, dx, dy, dz, tmax) -> np.ndarray:
    ir = P.inv_size32_cols
    irx, iry, irz = ir[0][prims], ir[1][prims], ir[2][prims]
    with np.errstate(divide="ignore", invalid="ignore"):
        px, py, pz = ox * irx, oy * iry, oz * irz
        ux, uy, uz = dx * irx, dy * iry, dz * irz
        a = ux * ux + uy * uy + uz * uz
        b = px * ux + py * uy + pz * uz
        cc = px * px + py * py + pz * pz - np.float32(1.0)
        sq = np.sqrt(b * b - a * cc)  # NaN: miss
        inv_a = np.float32(1.0) / a
        return _finish((-b - sq) * inv_a, (-b + sq) * inv_a, tmax)


_KERNELS = {BOX: _box_kernel, CYLINDER: _cylinder_kernel, ELLIPSOID: _ellipsoid_kernel}


def _primitive_normals(P: Primitives, prims: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Outward unit normals ``(n, 3)`` float32 of primitives ``prims`` at world ``points`` on their surfaces."""
    n = prims.shape[0]
    out = np.empty((n, 3), dtype=np.float32)
    kind = P.kind[prims]
    for k in (BOX, CYLINDER, ELLIPSOID):
        sel = np.flatnonzero(kind == k)
        if sel.size == 0:
            continue
        pr = prims[sel]
        qx = (points[sel, 0] - P.center[pr, 0]).astype(np.float32)
        qy = (points[sel, 1] - P.center[pr, 1]).astype(np.float32)
        qz = (points[sel, 2] - P.center[pr, 2]).astype(np.float32)
        sx, sy, sz = P.size32_cols[0][pr], P.size32_cols[1][pr], P.size32_cols[2][pr]
        if k == CYLINDER:  # rotationally symmetric: work in world axes
            radial = np.sqrt(qx * qx + qy * qy)
            cap = np.abs(qz) * sx >= radial * sz  # |qz| / hz >= radial / r
            inv = np.float32(1.0) / np.maximum(radial, np.float32(1e-12))
            out[sel, 0] = np.where(cap, 0.0, qx * inv)
            out[sel, 1] = np.where(cap, 0.0, qy * inv)
            out[sel, 2] = np.where(cap, np.sign(qz), 0.0)
            continue
        c, s_ = P.cos_yaw32[pr], P.sin_yaw32[pr]
        lx = c * qx + s_ * qy
        ly = c * qy - s_ * qx
        if k == BOX:
            rx, ry, rz = np.abs(lx) / sx, np.abs(ly) / sy, np.abs(qz) / sz
            ax_x = (rx >= ry) & (rx >= rz)
            ax_y = ~ax_x & (ry >= rz)
            ax_z = ~(ax_x | ax_y)
            nx = np.where(ax_x, np.sign(lx), 0.0).astype(np.float32)
            ny = np.where(ax_y, np.sign(ly), 0.0).astype(np.float32)
            nz = np.where(ax_z, np.sign(qz), 0.0).astype(np.float32)
        else:
            nx, ny, nz = lx / (sx * sx), ly / (sy * sy), qz / (sz * sz)
            inv = np.float32(1.0) / np.sqrt(nx * nx + ny * ny + nz * nz)
            nx, ny, nz = nx * inv, ny * inv, nz * inv
        out[sel, 0] = c * nx - s_ * ny
        out[sel, 1] = s_ * nx + c * ny
        out[sel, 2] = nz
    return out


# ----------------------------------------------------------------------------------------------- candidate pairs


_MAX_CELLS = 1 << 22


def _grid_shape(span_a: float, span_b: float, n_rays: int) -> tuple[int, int]:
    """Cells (n_a, n_b) covering the spans roughly square, about 8 rays per cell (at most 4M cells)."""
    target = int(np.clip(n_rays // 8, 16, _MAX_CELLS))
    cell = np.sqrt(max(span_a * span_b, 1e-12) / target)
    while True:
        n_a = max(1, int(np.ceil(span_a / cell)))
        n_b = max(1, int(np.ceil(span_b / cell)))
        if n_a * n_b <= _MAX_CELLS:
            return n_a, n_b
        cell *= 1.05


def _bin_rays(ia: np.ndarray, ib: np.ndarray, n_a: int, n_b: int) -> tuple[np.ndarray, np.ndarray]:
    """Sort rays by cell; returns (order, cell_start (n_a*n_b + 1,)). Keys above 16 bits are sorted by two
    stable 16-bit radix passes (numpy radix-sorts only 16-bit keys)."""
    n_cells = n_a * n_b
    if n_cells <= 1 << 16:
        key = (ia * n_b + ib).astype(np.uint16)
        order = np.argsort(key, kind="stable")
    else:
        key = ia.astype(np.int64) * n_b + ib
        order = np.argsort((key & 0xFFFF).astype(np.uint16), kind="stable")
        order = order[np.argsort((key[order] >> 16).astype(np.uint16), kind="stable")]
    counts = np.bincount(key, minlength=n_cells)
    cell_start = np.zeros(n_cells + 1, dtype=np.int64)
    np.cumsum(counts, out=cell_start[1:])
    return order, cell_start


def _expand_windows(
    prim: np.ndarray, ia0: np.ndarray, ncol: np.ndarray, ib0: np.ndarray, ib1: np.ndarray,
    n_a: int, n_b: int, wrap: bool, cell_start: np.ndarray,
):
    """Yield (positions in the cell-sorted ray order, primitive indices) chunks for primitives covering columns
    ia0 .. ia0+ncol-1 (mod n_a when ``wrap``) and rows ib0 .. ib1 of the ray grid."""
    if prim.size == 0:
        return
    rep = np.repeat(np.arange(prim.size), ncol)
    first = np.cumsum(ncol) - ncol
    col = ia0[rep] + (np.arange(rep.size) - first[rep])
    if wrap:
        col %= n_a
    starts = cell_start[col * n_b + ib0[rep]]
    ends = cell_start[col * n_b + ib1[rep] + 1]
    lengths = ends - starts
    keep = lengths > 0
    starts, lengths, owner = starts[keep], lengths[keep], prim[rep[keep]]
    if lengths.size == 0:
        return
    # emit in chunks of about _PAIR_CHUNK pairs
    csum = np.cumsum(lengths)
    bounds = np.searchsorted(csum, np.arange(_PAIR_CHUNK, int(csum[-1]) + _PAIR_CHUNK, _PAIR_CHUNK), side="left")
    lo = 0
    for hi in np.unique(np.minimum(bounds + 1, lengths.size)):
        if hi <= lo:
            continue
        st, ln, ow = starts[lo:hi], lengths[lo:hi], owner[lo:hi]
        total = int(ln.sum())
        offs = np.cumsum(ln) - ln
        pos = np.arange(total, dtype=np.int64) - np.repeat(offs - st, ln)
        yield pos, np.repeat(ow, ln).astype(np.int32)
        lo = hi


def _pairs_common_origin(P: Primitives, origin: np.ndarray, d: np.ndarray, tmax: float):
    """Candidate pairs for rays from one origin: bin by (azimuth, elevation), test bounding vertical cylinders.
    Returns ``(order, chunks)``: the cell-sorted ray order and an iterator of (kind, positions, primitives)."""
    n = d.shape[0]
    mean = d[:: max(1, n // 4096)].astype(np.float64).sum(axis=0)
    mh = np.hypot(mean[0], mean[1])
    e1 = mean[:2] / mh if mh > 1e-3 else np.array([1.0, 0.0])
    e2 = np.array([-e1[1], e1[0]])
    az = np.arctan2(d[:, 0] * np.float32(e2[0]) + d[:, 1] * np.float32(e2[1]),
                    d[:, 0] * np.float32(e1[0]) + d[:, 1] * np.float32(e1[1]))
    el = np.arcsin(np.clip(d[:, 2], -1.0, 1.0))
    az_lo, az_hi = float(az.min()), float(az.max())  # az, el are contiguous: fast reductions
    wrap = (az_hi - az_lo) > np.pi
    if wrap:
        az_lo, az_hi = -np.pi, np.pi
    el_lo, el_hi = float(el.min()), float(el.max())
    pad = 1e-4
    az_lo -= pad
    az_hi += pad
    el_lo -= pad
    el_hi += pad
    n_a, n_b = _grid_shape(az_hi - az_lo, el_hi - el_lo, n)
    ca = (az_hi - az_lo) / n_a
    cb = (el_hi - el_lo) / n_b
    ia = np.clip(((az - az_lo) / ca).astype(np.int32), 0, n_a - 1)
    ib = np.clip(((el - el_lo) / cb).astype(np.int32), 0, n_b - 1)
    order, cell_start = _bin_rays(ia, ib, n_a, n_b)

    bxy, br, bz0, bz1 = P.bounds()
    rel = bxy - origin[:2]
    dh = np.hypot(rel[:, 0], rel[:, 1])
    azc = np.arctan2(rel[:, 0] * e2[0] + rel[:, 1] * e2[1], rel[:, 0] * e1[0] + rel[:, 1] * e1[1])
    top = bz1 - origin[2]
    bot = bz0 - origin[2]
    near_h = np.maximum(dh - br, 0.0)
    far_h = dh + br
    el_max = np.where(top > 0, np.arctan2(top, near_h), np.arctan2(top, far_h))
    el_min = np.where(bot < 0, np.arctan2(bot, near_h), np.arctan2(bot, far_h))
    inside = dh <= br
    with np.errstate(divide="ignore", invalid="ignore"):
        half = np.where(inside, np.pi, np.arcsin(np.clip(br / np.maximum(dh, 1e-12), 0.0, 1.0)))
    vgap = np.where(bot > 0, bot, np.where(top < 0, -top, 0.0))
    keep = np.hypot(near_h, vgap) <= tmax
    keep &= (el_max >= el_lo) & (el_min <= el_hi)
    margin = 1e-4
    lo = azc - half - margin
    hi = azc + half + margin
    if wrap:
        full = half >= np.pi / 2
        ia0 = np.floor((lo - az_lo) / ca).astype(np.int64)
        ia1 = np.floor((hi - az_lo) / ca).astype(np.int64)
        ncol = np.minimum(ia1 - ia0 + 1, n_a)
        ia0 = np.where(full, 0, ia0 % n_a)
        ncol = np.where(full, n_a, ncol)
    else:
        # the rays span less than pi of azimuth around their mean direction (0): intersect the primitive's
        # interval, also shifted by +-2 pi (it may wrap across +-pi), with theirs and keep the hull of the overlap;
        # primitives behind the fan are culled
        full = half >= np.pi / 2
        cut_lo = np.full(lo.shape, np.inf)
        cut_hi = np.full(lo.shape, -np.inf)
        for shift in (0.0, -2 * np.pi, 2 * np.pi):
            a, b = np.maximum(lo + shift, az_lo), np.minimum(hi + shift, az_hi)
            overlap = a <= b
            cut_lo = np.where(overlap, np.minimum(cut_lo, a), cut_lo)
            cut_hi = np.where(overlap, np.maximum(cut_hi, b), cut_hi)
        cut_lo = np.where(full, az_lo, cut_lo)
        cut_hi = np.where(full, az_hi, cut_hi)
        keep &= cut_lo <= cut_hi
        ia0 = np.clip(np.floor((np.where(keep, cut_lo, az_lo) - az_lo) / ca), 0, n_a - 1).astype(np.int64)
        ia1 = np.clip(np.floor((np.where(keep, cut_hi, az_lo) - az_lo) / ca), 0, n_a - 1).astype(np.int64)
        ncol = ia1 - ia0 + 1
    ib0 = np.clip(np.floor((el_min - margin - el_lo) / cb), 0, n_b - 1).astype(np.int64)
    ib1 = np.clip(np.floor((el_max + margin - el_lo) / cb), 0, n_b - 1).astype(np.int64)
    nearest = np.hypot(near_h, vgap)
    return order, _by_kind(P, keep, ia0, ncol, ib0, ib1, n_a, n_b, wrap, cell_start, nearest)


def _by_kind(P, keep, ia0, ncol, ib0, ib1, n_a, n_b, wrap, cell_start, nearest=None, groups: int = 4):
    """Pairs by kind; with ``nearest`` (each primitive's smallest possible hit distance) in ``groups`` batches
    from near to far, so the caller can skip pairs whose ray already hit something nearer."""
    kept = np.flatnonzero(keep)
    if nearest is None or kept.size < 4 * groups:
        batches = [kept]
    else:
        batches = np.array_split(kept[np.argsort(nearest[kept], kind="stable")], groups)
    for batch in batches:
        for kind in (BOX, CYLINDER, ELLIPSOID):
            k = np.sort(batch[P.kind[batch] == kind])
            for pos, prims in _expand_windows(k, ia0[k], ncol[k], ib0[k], ib1[k], n_a, n_b, wrap, cell_start):
                yield kind, pos, prims


def _pairs_common_direction(P: Primitives, o: np.ndarray, direction: np.ndarray, tmax: float):
    """Candidate pairs for parallel rays: bin origins on the plane perpendicular to the direction and test the
    primitives' bounding spheres projected onto it."""
    n = o.shape[0]
    s = direction
    helper = np.array([0.0, 0.0, 1.0]) if abs(s[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    e1 = np.cross(s, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(s, e1)
    a = _dot_rows(o, e1)
    b = _dot_rows(o, e2)
    along = _dot_rows(o, s)
    pad = 1e-3
    a_lo, a_hi = a.min() - pad, a.max() + pad
    b_lo, b_hi = b.min() - pad, b.max() + pad
    n_a, n_b = _grid_shape(a_hi - a_lo, b_hi - b_lo, n)
    ca = (a_hi - a_lo) / n_a
    cb = (b_hi - b_lo) / n_b
    ia = np.clip(((a - a_lo) / ca).astype(np.int32), 0, n_a - 1)
    ib = np.clip(((b - b_lo) / cb).astype(np.int32), 0, n_b - 1)
    order, cell_start = _bin_rays(ia, ib, n_a, n_b)

    bxy, br, bz0, bz1 = P.bounds()
    # the bounding vertical cylinder projects to a "stadium": its axis' two end points, widened by the radius
    # times the horizontal part of each plane axis
    h1 = bxy[:, 0] * e1[0] + bxy[:, 1] * e1[1]
    h2 = bxy[:, 0] * e2[0] + bxy[:, 1] * e2[1]
    ends_a = np.stack([h1 + bz0 * e1[2], h1 + bz1 * e1[2]])
    ends_b = np.stack([h2 + bz0 * e2[2], h2 + bz1 * e2[2]])
    wa = br * np.hypot(e1[0], e1[1]) + 1e-3
    wb = br * np.hypot(e2[0], e2[1]) + 1e-3
    pa_lo, pa_hi = ends_a.min(axis=0) - wa, ends_a.max(axis=0) + wa
    pb_lo, pb_hi = ends_b.min(axis=0) - wb, ends_b.max(axis=0) + wb
    centre_s = bxy[:, 0] * s[0] + bxy[:, 1] * s[1] + 0.5 * (bz0 + bz1) * s[2]
    R = np.hypot(br, 0.5 * (bz1 - bz0)) + 1e-3
    keep = (centre_s + R >= along.min()) & (centre_s - R <= along.max() + tmax)
    keep &= (pa_hi >= a_lo) & (pa_lo <= a_hi) & (pb_hi >= b_lo) & (pb_lo <= b_hi)
    ia0 = np.clip(np.floor((pa_lo - a_lo) / ca), 0, n_a - 1).astype(np.int64)
    ia1 = np.clip(np.floor((pa_hi - a_lo) / ca), 0, n_a - 1).astype(np.int64)
    ib0 = np.clip(np.floor((pb_lo - b_lo) / cb), 0, n_b - 1).astype(np.int64)
    ib1 = np.clip(np.floor((pb_hi - b_lo) / cb), 0, n_b - 1).astype(np.int64)
    # batches ordered along the direction: origins are blocked by the first occluders met
    return order, _by_kind(P, keep, ia0, ia1 - ia0 + 1, ib0, ib1, n_a, n_b, False, cell_start, centre_s)


def _pairs_brute_force(P: Primitives, o: np.ndarray, d: np.ndarray, tmax: np.ndarray):
    """Candidate pairs for arbitrary rays: every ray against every primitive's bounding sphere, in chunks.
    Returns ``(order, chunks)`` like :func:`_pairs_common_origin` (the order is the identity)."""
    return np.arange(d.shape[0]), _brute_force_chunks(P, o, d, tmax)


def _brute_force_chunks(P: Primitives, o: np.ndarray, d: np.ndarray, tmax: np.ndarray):
    bxy, br, bz0, bz1 = P.bounds()
    centre = np.column_stack([bxy, 0.5 * (bz0 + bz1)])
    R2 = (np.hypot(br, 0.5 * (bz1 - bz0)) + 1e-3) ** 2
    step = max(1, (1 << 22) // max(len(P), 1))
    for lo in range(0, d.shape[0], step):
        hi = min(lo + step, d.shape[0])
        w = centre[None, :, :] - o[lo:hi, None, :]  # (r, P, 3)
        tc = np.einsum("rpk,rk->rp", w, d[lo:hi].astype(np.float64))
        dist2 = np.einsum("rpk,rpk->rp", w, w) - tc * tc
        R = np.sqrt(R2)[None, :]
        ok = (dist2 <= R2[None, :]) & (tc + R > 0) & (tc - R < tmax[lo:hi, None])
        r_idx, p_idx = np.nonzero(ok)
        for kind in (BOX, CYLINDER, ELLIPSOID):
            sel = P.kind[p_idx] == kind
            if sel.any():
                yield kind, (r_idx[sel] + lo).astype(np.int64), p_idx[sel].astype(np.int32)


# ----------------------------------------------------------------------------------------------- terrain


def _plane_terms(T: Terrain, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Height of the origin(s) above the base plane and its rate along each ray (float32)."""
    g = T.gradient
    o_rows = o if o.ndim == 2 else o[None, :]
    f0 = o_rows[:, 2] - T.base_height - g[0] * o_rows[:, 0] - g[1] * o_rows[:, 1]
    s = d[:, 2] - np.float32(g[0]) * d[:, 0] - np.float32(g[1]) * d[:, 1]
    return np.broadcast_to(f0, (d.shape[0],)).astype(np.float32), s.astype(np.float32)


def _terrain_normals(T: Terrain, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Upward unit normals ``(n, 3)`` float32 of the terrain at world ``(x, y)`` (float32 bump phases)."""
    W = T.bump_wavevector
    gx = np.full(x.shape, np.float32(T.gradient[0]), dtype=np.float32)
    gy = np.full(x.shape, np.float32(T.gradient[1]), dtype=np.float32)
    if W.shape[0]:
        x0, y0 = float(np.mean(x[:1])), float(np.mean(y[:1]))  # local origin keeps float32 phases precise
        xr = (x - x0).astype(np.float32)
        yr = (y - y0).astype(np.float32)
        arg = np.empty(x.shape, dtype=np.float32)
        for A, (wx, wy), ph in zip(T.bump_amplitude, W, T.bump_phase):
            np.multiply(xr, np.float32(wx), out=arg)
            arg += yr * np.float32(wy)
            arg += np.float32(np.mod(wx * x0 + wy * y0 + ph, 2 * np.pi))
            np.cos(arg, out=arg)
            gx -= np.float32(-A * wx) * arg
            gy -= np.float32(-A * wy) * arg
    out = np.empty((x.shape[0], 3), dtype=np.float32)
    inv = np.float32(1.0) / np.sqrt(gx * gx + gy * gy + np.float32(1.0))
    out[:, 0] = -gx * inv
    out[:, 1] = -gy * inv
    out[:, 2] = inv
    return out


def _ray_terms(T: Terrain, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per-ray coefficients of ``f(t) = f0 + s t - sum_k A_k sin(alpha_k + beta_k t)`` (height above the
    terrain along the ray): float32 ``f0 (m,), s (m,), alpha (K, m or 1), beta (K, m)``. For one origin alpha
    is (K, 1) and broadcasts."""
    f0, s = _plane_terms(T, o, d)
    W = T.bump_wavevector
    o_rows = o if o.ndim == 2 else o[None, :]
    phase = o_rows[:, 0:1] * W[:, 0] + o_rows[:, 1:2] * W[:, 1] + T.bump_phase  # (1 or m, K)
    alpha = np.ascontiguousarray(np.mod(phase, 2 * np.pi).T, dtype=np.float32)
    W32 = W.astype(np.float32)
    beta = W32[:, 0:1] * d[:, 0][None, :]
    beta += W32[:, 1:2] * d[:, 1][None, :]
    return f0, s, alpha, beta


def _cols(a: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Columns ``idx`` of a (K, m) term array; a (K, 1) array (shared by all rays) is returned as is."""
    return a if a.shape[1] == 1 else a[:, idx]


def _height_above(A: np.ndarray, f0, s, al, be, t: np.ndarray) -> np.ndarray:
    """``f(t)``; ``al, be`` are (K, ...) and broadcast with ``t`` (e.g. (K, m) with t (b, m))."""
    val = s * t
    val += f0
    arg = np.empty_like(val)
    for k in range(A.size):
        np.multiply(be[k], t, out=arg)
        arg += al[k]
        np.sin(arg, out=arg)
        arg *= A[k]
        val -= arg
    return val


def _illinois(A, f0, s, al, be, a_t, a_f, b_t, b_f, max_iter: int = 10) -> np.ndarray:
    """Root in brackets ``[a_t, b_t]`` with ``a_f > 0 >= b_f`` by Illinois regula falsi; rays leave the loop once
    the estimate moves less than 1e-5 of the distance (about 8 iterations for the widest march brackets)."""
    out = b_t.copy()
    live = np.arange(a_t.size)
    prev = np.full(a_t.size, np.inf, dtype=np.float32)
    side = np.zeros(a_t.size, dtype=np.int8)
    for it in range(max_iter):
        denom = a_f - b_f
        tm = (a_t * (-b_f) + b_t * a_f) / np.where(denom > 0, denom, np.float32(1.0))
        tm = np.clip(tm, a_t, b_t)
        fm = _height_above(A, f0, s, al, be, tm)
        pos = fm > 0
        a_t = np.where(pos, tm, a_t)
        a_f = np.where(pos, fm, a_f)
        b_t = np.where(pos, b_t, tm)
        b_f = np.where(pos, b_f, fm)
        b_f = np.where(pos & (side == 1), b_f * np.float32(0.5), b_f)
        a_f = np.where(~pos & (side == -1), a_f * np.float32(0.5), a_f)
        side = np.where(pos, 1, -1).astype(np.int8)
        out[live] = tm
        if it % 2 == 1 and it < max_iter - 1:  # drop converged rays every other iteration
            moving = np.abs(tm - prev) > np.float32(1e-5) * tm + np.float32(1e-5)
            if not moving.all():
                keep = np.flatnonzero(moving)
                live, a_t, a_f, b_t, b_f, side, tm = (v[keep] for v in (live, a_t, a_f, b_t, b_f, side, tm))
                f0, s = f0[keep], s[keep]
                al, be = _cols(al, keep), be[:, keep]
                if live.size == 0:
                    break
        prev = tm
    return out


def _secant(A, f0, s, al, be, a_t, a_f, b_t, b_f, iters: int = 3) -> np.ndarray:
    """Root in narrow brackets ``[a_t, b_t]`` (``a_f > 0 >= b_f``, f nearly linear inside): plain secant steps
    from the two ends; rays whose estimate leaves the bracket or has not settled finish with Illinois."""
    t0, f0_, t1, f1 = a_t, a_f, b_t, b_f
    for _ in range(iters):
        denom = f1 - f0_
        t2 = t1 - f1 * (t1 - t0) / np.where(denom != 0, denom, np.float32(-1.0))
        t0, f0_ = t1, f1
        t1 = t2
        f1 = _height_above(A, f0, s, al, be, t1)
    settled = (np.abs(t1 - t0) <= np.float32(1e-5) * np.abs(t1) + np.float32(1e-5)) & (t1 >= a_t) & (t1 <= b_t)
    bad = np.flatnonzero(~settled)
    if bad.size:
        t1[bad] = _illinois(A, f0[bad], s[bad], _cols(al, bad), be[:, bad], a_t[bad], a_f[bad], b_t[bad], b_f[bad])
    return t1


def _terrain_distance(
    T: Terrain, o: np.ndarray, d: np.ndarray, tmax: np.ndarray, grid_shape: tuple[int, int] | None = None,
    grid_stride: tuple[int, int] = (4, 4),
) -> np.ndarray:
    """Distance to the first terrain crossing of each ray within ``tmax`` (inf if none).

    ``grid_shape=(H, W)``: the rays (from one origin) are a row-major grid of neighbouring directions. Then only
    every ``grid_stride``-th row and column (and the last ones) are marched (stride 1: that axis is not
    interpolated, e.g. across the unevenly spaced beams of a LiDAR); every other ray starts from the bilinear mix of its
    4 coarse neighbours' distances and is refined inside a narrow bracket once ``f(lo) > 0 >= f(hi)`` is verified
    there. Rays whose neighbours disagree (object or terrain silhouettes, sky/ground borders) are marched in full;
    rays whose whole coarse neighbourhood misses the terrain are declared misses."""
    n = d.shape[0]
    common = o.ndim == 1
    if not (common and grid_shape is not None and grid_shape[0] * grid_shape[1] == n
            and min(grid_shape) >= 2 and T.bump_bound > 0):
        return _terrain_march(T, o, d, tmax)
    H, W = grid_shape
    kh, kw = grid_stride
    if (kh > 1 and H < 3 * kh) or (kw > 1 and W < 3 * kw) or (kh == 1 and kw == 1):
        return _terrain_march(T, o, d, tmax)
    rows = np.unique(np.r_[np.arange(0, H, kh), H - 1])
    cols = np.unique(np.r_[np.arange(0, W, kw), W - 1])
    coarse = (rows[:, None] * W + cols[None, :]).ravel()
    far = np.float32(tmax.max())
    tc = _terrain_march(T, o, d[coarse], np.full(coarse.size, far, dtype=np.float32)).reshape(rows.size, cols.size)
    out = np.full(n, np.inf, dtype=np.float32)
    out[coarse] = tc.ravel()

    # coarse cell of each row / column and the position inside it
    ci = np.clip(np.searchsorted(rows, np.arange(H), side="right") - 1, 0, rows.size - 2)
    cj = np.clip(np.searchsorted(cols, np.arange(W), side="right") - 1, 0, cols.size - 2)
    fr = ((np.arange(H) - rows[ci]) / (rows[ci + 1] - rows[ci])).astype(np.float32)[:, None]
    fc = ((np.arange(W) - cols[cj]) / (cols[cj + 1] - cols[cj])).astype(np.float32)[None, :]
    if kw == 1:  # every column is coarse: interpolate along rows only (same column)
        cj = np.arange(W)
        fc = np.zeros((1, W), dtype=np.float32)
    if kh == 1:
        ci = np.arange(H)
        fr = np.zeros((H, 1), dtype=np.float32)
    dj = 0 if kw == 1 else 1
    di = 0 if kh == 1 else 1
    t00 = tc[ci[:, None], cj[None, :]]
    t01 = tc[ci[:, None], cj[None, :] + dj]
    t10 = tc[ci[:, None] + di, cj[None, :]]
    t11 = tc[ci[:, None] + di, cj[None, :] + dj]
    lo4 = np.minimum(np.minimum(t00, t01), np.minimum(t10, t11))
    hi4 = np.maximum(np.maximum(t00, t01), np.maximum(t10, t11))
    is_coarse = np.zeros((H, W), dtype=bool)
    is_coarse[rows[:, None], cols[None, :]] = True
    # grazing rays (long stretches close to the ground, where a crest between neighbours can hide) are marched
    f0, s = _plane_terms(T, o, d)
    with np.errstate(divide="ignore"):
        slab = np.float32(2 * T.bump_bound) / np.maximum(-s, np.float32(1e-9))
    steep = (slab <= np.float32(16 * T.min_wavelength / 6.0)).reshape(H, W)
    with np.errstate(invalid="ignore"):
        smooth = np.isfinite(hi4) & (hi4 <= np.float32(1.25) * lo4) & ~is_coarse & steep
    # misses: the cell and its 8 neighbour cells have no terrain at any corner
    fin = np.isfinite(tc)
    if kh > 1:
        fin = fin[:-1] | fin[1:]
    if kw > 1:
        fin = fin[:, :-1] | fin[:, 1:]
    cell_miss = ~fin
    pad = np.pad(cell_miss, 1, constant_values=True)
    safe = np.ones_like(cell_miss)
    for ei in range(3):
        for ej in range(3):
            safe &= pad[ei:ei + cell_miss.shape[0], ej:ej + cell_miss.shape[1]]
    miss = safe[ci[:, None], cj[None, :]] & ~is_coarse

    pred = np.flatnonzero(smooth.ravel())
    hidden = smooth.copy()  # smooth rays; those left out of `smooth` below are hidden behind objects
    if pred.size:
        pr, pc = np.divmod(pred, W)
        wr, wc = fr[pr, 0], fc[0, pc]
        c00, c01 = t00.ravel()[pred], t01.ravel()[pred]
        c10, c11 = t10.ravel()[pred], t11.ravel()[pred]
        guess = (c00 * (1 - wc) + c01 * wc) * (1 - wr) + (c10 * (1 - wc) + c11 * wc) * wr
        spread = (hi4.ravel()[pred] - lo4.ravel()[pred]) / lo4.ravel()[pred]
        delta = np.minimum(np.float32(0.01) + spread, np.float32(0.3))
        lo = guess * (1 - delta)
        hi = guess * (1 + delta)
        visible = tmax[pred] >= lo  # a nearer object hides the terrain of the others
        pred, lo, hi = pred[visible], lo[visible], hi[visible]
        smooth.ravel()[:] = False
        smooth.ravel()[pred] = True
        f0, s, al, be = _ray_terms(T, o, d[pred])
        A = T.bump_amplitude.astype(np.float32)
        f_lo = _height_above(A, f0, s, al, be, lo)
        f_hi = _height_above(A, f0, s, al, be, hi)
        ok = (f_lo > 0) & (f_hi <= 0)
        good = np.flatnonzero(ok)
        if good.size:
            out[pred[good]] = _secant(A, f0[good], s[good], _cols(al, good), be[:, good], lo[good], f_lo[good],
                                      hi[good], f_hi[good])
        smooth.ravel()[pred[~ok]] = False  # bracket check failed: march these in full
        hidden.ravel()[pred[~ok]] = False
    rest = np.flatnonzero(~(smooth | hidden | miss | is_coarse).ravel())
    if rest.size:
        out[rest] = _terrain_march(T, o, d[rest], tmax[rest])
    out[out > tmax] = np.inf
    return out


def _terrain_march(T: Terrain, o: np.ndarray, d: np.ndarray, tmax: np.ndarray) -> np.ndarray:
    """Distance to the first terrain crossing of each ray within ``tmax`` (inf if none): march + Illinois."""
    n = d.shape[0]
    out = np.full(n, np.inf, dtype=np.float32)
    g = T.gradient
    o_rows = o if o.ndim == 2 else o[None, :]
    f0 = (o_rows[:, 2] - T.base_height - g[0] * o_rows[:, 0] - g[1] * o_rows[:, 1]).astype(np.float64)
    f0 = np.broadcast_to(f0, (n,))
    d64 = d.astype(np.float64)
    s = d64[:, 2] - g[0] * d64[:, 0] - g[1] * d64[:, 1]  # rate of height above the plane
    B = T.bump_bound
    tmax64 = tmax.astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        if B <= 0.0:
            t = np.where(f0 <= 0, 0.0, np.where(s < 0, -f0 / s, np.inf))
            ok = t <= tmax64
            out[ok] = t[ok]
            return out
        # the ray is within B of the plane for t in [ta, tb]
        ta = np.where(s < 0, np.maximum((B - f0) / s, 0.0), 0.0)
        tb = np.where(s < 0, (-B - f0) / s, np.where(s > 0, (B - f0) / s, np.inf))
    cand = (f0 < B) | (s < 0)
    cand &= ta < tmax64
    tb = np.minimum(tb, tmax64)
    cand &= tb > ta
    idx = np.flatnonzero(cand)
    if idx.size == 0:
        return out
    A = T.bump_amplitude.astype(np.float32)
    f0c, sc, alpha, beta = _ray_terms(T, o if o.ndim == 1 else o[idx], d[idx])
    tac = ta[idx].astype(np.float32)
    tbc = tb[idx].astype(np.float32)

    step = T.min_wavelength / 6.0
    nseg = np.clip(np.ceil((tbc - tac) / step), 1, _MAX_STEPS)
    nseg = (2 ** np.ceil(np.log2(nseg))).astype(np.int64)  # buckets 1, 2, 4, ..., 64
    t_lo = np.empty(idx.size, dtype=np.float32)
    t_hi = np.empty(idx.size, dtype=np.float32)
    f_lo = np.empty(idx.size, dtype=np.float32)
    f_hi = np.empty(idx.size, dtype=np.float32)
    found = np.zeros(idx.size, dtype=bool)
    start_below = np.zeros(idx.size, dtype=bool)
    span = tbc - tac
    for S in np.unique(nseg):
        S = int(S)
        members = np.flatnonzero(nseg == S)
        frac = np.arange(S + 1, dtype=np.float32) / np.float32(S)
        block = min(S, 8)  # samples per block; rays that found their crossing leave after each block
        chunk = max(1, _MARCH_CHUNK // (block + 1))
        for c0 in range(0, members.size, chunk):
            active = members[c0:c0 + chunk]
            for j0 in range(0, S, block):
                if active.size == 0:
                    break
                fr = frac[j0:j0 + block + 1][:, None]  # (b, 1): samples along axis 0, rays along axis 1
                tg = tac[active][None, :] + span[active][None, :] * fr
                F = _height_above(A, f0c[active], sc[active], _cols(alpha, active), beta[:, active], tg)
                neg = F <= 0
                has = neg.any(axis=0)
                hit_cols = np.flatnonzero(has)
                if hit_cols.size:
                    first = np.argmax(neg[:, hit_cols], axis=0)
                    prev = np.maximum(first - 1, 0)
                    sub = active[hit_cols]
                    found[sub] = True
                    start_below[sub] = (first == 0) & (j0 == 0)
                    t_hi[sub] = tg[first, hit_cols]
                    f_hi[sub] = F[first, hit_cols]
                    t_lo[sub] = tg[prev, hit_cols]
                    f_lo[sub] = F[prev, hit_cols]
                active = active[~has]
    ref = np.flatnonzero(found & ~start_below)
    if ref.size:
        out[idx[ref]] = _illinois(A, f0c[ref], sc[ref], _cols(alpha, ref), beta[:, ref], t_lo[ref], f_lo[ref],
                                  t_hi[ref], f_hi[ref])
    sb = np.flatnonzero(start_below)
    if sb.size:
        out[idx[sb]] = tac[sb]
    return out
