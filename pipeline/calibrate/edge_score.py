"""Target-free LiDAR-camera alignment score: how well LiDAR depth edges land on image edges under an extrinsic.

calibrate scores the alignment on the drive itself before (initial guess) and after (result) and keeps the initial
guess when the result does not improve on it. The score follows Levinson & Thrun ("Automatic online calibration of
cameras and lasers", RSS 2013): the silhouettes of foreground objects are both depth edges of the LiDAR scan and
intensity edges of the image, so under the right extrinsic the scan's depth-edge points fall on image edges.

Conventions:

- Points are ``(N, 3)`` arrays in the camera optical frame (x right, y down, z forward; metres), or in the LiDAR
  frame for :func:`drive_score`, which maps them with ``T_cam_lidar`` (``p_cam = T_cam_lidar @ p_lidar``, see
  :mod:`pipeline.core.geometry`). The camera is a :class:`pipeline.core.camera.PinholeCamera` (plumb_bob distortion, NaN
  pixels for fold-back).
- Pixel coordinates ``(u, v)`` have pixel centres at integers (OpenCV); images are ``(H, W)`` arrays indexed
  ``[row, col] = [v, u]``. Points are assigned to pixels as :func:`pipeline.core.depth.depth_image` does: a point is in
  view when ``z > 0``, it is not folded back and ``-0.5 <= u < W - 0.5``, ``-0.5 <= v < H - 0.5``, and it lands in
  pixel ``(floor(u + 0.5), floor(v + 0.5))``.

Image edges (:func:`edge_map`): grey image, Gaussian blur (sigma :data:`BLUR_SIGMA_PX`), Canny with thresholds set
from the image's own gradient magnitudes (high = the :data:`CANNY_HIGH_PERCENTILE` th percentile of the Sobel
magnitude, at least :data:`CANNY_MIN_HIGH`; low = :data:`CANNY_LOW_RATIO` x high, so the map adapts to contrast),
then the Euclidean distance ``d`` of every pixel to the nearest edge pixel (:func:`edge_distance`) and
``exp(-d / sigma_px)`` (:func:`edge_fall_off`): 1 on an edge, decaying with distance (a smooth, bounded version of
Levinson–Thrun's inverse distance transform).

Depth edges (:func:`depth_discontinuities`), Levinson–Thrun's comparison of a point with its neighbours along the
scan line, moved to the image so that it needs no ring indices: the points in view are z-buffered into a sparse
depth image (camera z of the nearest point per pixel, 0 where empty: the rule of
:func:`pipeline.core.depth.depth_image`,
done here in NumPy on the pixels :meth:`PinholeCamera.project` already gave, without a second projection and
without torch's thread pool, which costs more than the work on a frame's few thousand points), max-filtered over
``+-band_deg`` vertically (LiDAR scan lines are nearly horizontal in the image; the band follows a slightly tilted
line and stays below the next ring). A point's neighbours are the nearest occupied columns strictly to its left and
to its right in its row of that image (its neighbours among the sorted indices of the occupied pixels, no Python
loop), counted only within ``gap_deg``, so the test adapts to any point density. A point is on a depth edge when

- a neighbour is farther by more than ``min_relative_jump`` of the point's depth (weight: the relative jump
  ``(z_far - z) / z``, clipped at 1), or
- it has a neighbour on one side and none on the other (the beam beyond the object went to the sky or out of
  range; weight 1). Points within ``gap_deg`` of the left or right image border are not tested for this (their
  scan line goes on outside the image).

This finds vertical (and slanted) silhouettes, as in Levinson–Thrun (``kind="sides"``, what the score gate uses).
:func:`depth_edge_points` with ``kind="tops"`` runs the same test turned by 90 degrees, between rings along the image
columns, for object tops and the skyline (used by :mod:`pipeline.calibrate.refine`): there the band across is the
*nearest* point within it (the farthest would mark a jump beside every side silhouette), a point with a neighbour
below and none above is a top against the sky, and nothing is lost below it (the ground ends a scan there), except
on the scan's own top ring (:func:`scan_top_ring`), above which no beam exists.
Only the *foreground* side of a jump is marked: the silhouette belongs to the nearer object, which both sensors see,
while the background next to it may be hidden from the camera by the parallax between the sensors.

Score (:func:`alignment_score`): the weighted mean of the edge map at the depth-edge points (bilinear, at their
sub-pixel positions: :func:`sample_bilinear`), in [0, 1], higher is better; NaN when no point is in view or none is
on a depth edge.
:func:`drive_score` is the mean of the per-frame scores over the frames where it is defined.

Resolution: ``sigma_px`` is in pixels (3 px suits network-size images of 384-512 px width; at 1920 x 1200 larger
values such as 10-12 px tolerate the small residual errors of a good calibration better): calibrate's edge maps use
:func:`edge_sigma_px`, width / :data:`EDGE_SIGMA_DIVISOR` (12 px at 1920), at least 3 px. The depth-edge windows
are angles converted with the camera's focal lengths, so the depth-edge test does not depend on the image size.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import transform_points

__all__ = ["EDGE_SIGMA_DIVISOR", "edge_sigma_px", "edge_map", "image_edges", "edge_distance", "edge_fall_off",
           "depth_edge_points", "depth_discontinuities", "scan_top_ring", "sample_bilinear", "alignment_score",
           "frame_scores", "drive_score"]

BLUR_SIGMA_PX = 1.0  #: Gaussian blur before Canny, pixels
CANNY_HIGH_PERCENTILE = 90.0  #: Canny's high threshold: this percentile of the image's Sobel gradient magnitude
CANNY_MIN_HIGH = 20.0  #: ... but at least this (a 5-grey-level step), so flat images give no noise edges
CANNY_LOW_RATIO = 0.4  #: Canny's low threshold as a fraction of the high one
EDGE_SIGMA_DIVISOR = 160.0  #: calibrate's image-edge fall-off: width / 160 px (12 px at 1920), at least 3 px
REMAP_MAX_SIDE = 32766  #: OpenCV's remap takes maps of fewer than 32767 columns (SHRT_MAX)


def edge_sigma_px(camera: PinholeCamera) -> float:
    """The fall-off of calibrate's edge maps for this camera, pixels: width / :data:`EDGE_SIGMA_DIVISOR`, at least
    3 px."""
    return max(3.0, camera.width / EDGE_SIGMA_DIVISOR)


def edge_map(image_bgr: np.ndarray, *, sigma_px: float = 3.0, profile: str = "exponential") -> np.ndarray:
    """``(H, W)`` float32 edge map in [0, 1] of a ``(H, W, 3)`` uint8 BGR (or ``(H, W)`` grey) image:
    ``exp(-d / sigma_px)`` with ``d`` the distance in pixels to the nearest Canny edge (all 0 without edges); with
    ``profile="gaussian"`` ``exp(-d^2 / (2 sigma_px^2))``, smooth on the edge (for curvatures, see
    :mod:`pipeline.calibrate.observability`)."""
    image = np.asarray(image_bgr)
    if image.dtype != np.uint8 or not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
        raise ValueError(f"edge_map: expected a (H, W, 3) BGR or (H, W) grey uint8 image, got {image.dtype} "
                         f"{image.shape}")
    if not sigma_px > 0:
        raise ValueError(f"edge_map: sigma_px must be positive, got {sigma_px}")
    return edge_fall_off(edge_distance(image), sigma_px, profile)


def image_edges(image: np.ndarray) -> np.ndarray:
    """``(H, W)`` uint8 Canny edges (255 on an edge) of a uint8 BGR or grey image, with the thresholds of the module
    docstring (the edges :func:`edge_map` measures distances to)."""
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    grey = cv2.GaussianBlur(grey, (0, 0), BLUR_SIGMA_PX)
    magnitude = np.hypot(cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1))
    high = max(float(np.percentile(magnitude, CANNY_HIGH_PERCENTILE)), CANNY_MIN_HIGH)
    return cv2.Canny(grey, CANNY_LOW_RATIO * high, high, L2gradient=True)


def edge_distance(image: np.ndarray) -> np.ndarray:
    """``(H, W)`` float32 pixels from each pixel to the nearest :func:`image_edges` edge of a uint8 BGR or grey image
    (exact Euclidean distance transform; inf everywhere when the image has no edge)."""
    edges = image_edges(image)
    if not edges.any():
        return np.full(edges.shape, np.inf, np.float32)
    return cv2.distanceTransform((edges == 0).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def edge_fall_off(distance: np.ndarray, sigma_px: float, profile: str = "exponential") -> np.ndarray:
    """``(H, W)`` float32 edge map in [0, 1] of an :func:`edge_distance` map ``d`` (float32, pixels):
    ``exp(-d / sigma_px)``, or with ``profile="gaussian"`` ``exp(-d^2 / (2 sigma_px^2))``."""
    if profile not in ("exponential", "gaussian"):
        raise ValueError(f"edge_fall_off: profile must be 'exponential' or 'gaussian', got {profile!r}")
    out = np.empty(np.shape(distance), np.float32)  # one buffer, no temporaries: a 1920 x 1200 map is 9 MB
    if profile == "gaussian":
        np.square(distance, out=out)
        np.negative(out, out=out)
        np.divide(out, np.float32(2 * sigma_px**2), out=out)
    else:
        np.negative(distance, out=out)
        np.divide(out, np.float32(sigma_px), out=out)
    return np.exp(out, out=out)


def _pixels(angle_deg: float, focal_px: float) -> int:
    """Pixels spanned by ``angle_deg`` at the image centre (at least 1)."""
    return max(1, int(np.ceil(focal_px * np.tan(np.deg2rad(angle_deg)))))


def _zbuffer(row: np.ndarray, col: np.ndarray, z: np.ndarray, height: int, width: int) -> np.ndarray:
    """``(height, width)`` float32 image of the nearest ``z`` per pixel, 0 where no point lands."""
    depth = np.full(height * width, np.inf, np.float32)
    np.minimum.at(depth, row * width + col, z.astype(np.float32))
    depth[np.isinf(depth)] = 0.0
    return depth.reshape(height, width)


def _nearest_along(occupied: np.ndarray, line: np.ndarray, col: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Column of the nearest occupied pixel strictly before (``-1`` if none) and strictly after (``W`` if none)
    pixel ``(line, col)`` along its line of ``occupied`` (``(lines, W)`` bool), for each pair: its neighbours among
    the sorted flat indices of the occupied pixels, kept where they lie on the same line."""
    length = occupied.shape[1]
    flat = np.flatnonzero(occupied)
    if flat.size == 0:
        return np.full(line.shape, -1, np.int64), np.full(line.shape, length, np.int64)
    start = line * length
    at = np.searchsorted(flat, start + col)  # the first occupied pixel at or after (line, col)
    at_after = at + (flat[np.minimum(at, flat.size - 1)] == start + col)  # ... strictly after
    before = flat[np.maximum(at - 1, 0)] - start
    after = flat[np.minimum(at_after, flat.size - 1)] - start
    before = np.where((at > 0) & (before >= 0), before, -1)
    after = np.where((at_after < flat.size) & (after < length), after, length)
    return before, after


def depth_edge_points(
    points_cam: np.ndarray,
    camera: PinholeCamera,
    *,
    kind: str = "sides",
    band_deg: float = 0.15,
    gap_deg: float = 0.6,
    min_relative_jump: float = 0.3,
    scan_top: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(m,)`` into ``points_cam`` (``(N, 3)``, camera frame) of the points on the near side of a depth edge,
    and their weights ``(m,)`` in (0, 1] (test and weights in the module docstring).

    ``kind="sides"`` compares a point with its neighbours to the left and right (vertical and slanted silhouettes);
    ``gap_deg`` must exceed the LiDAR's horizontal angular spacing (0.1-0.2 deg for 16-64 beam spinning LiDARs at
    10 Hz) by a few dropouts, and ``band_deg`` should stay below half its vertical ring spacing. ``kind="tops"``
    compares it with its neighbours above and below (object tops and the skyline), the same test turned by 90 deg:
    ``gap_deg`` must then exceed the ring spacing (about 2 deg covers 16-128 beam sensors) and ``band_deg`` the
    horizontal spacing. A point with a neighbour below and none above is a top against the sky, unless it is on the
    scan's top ring (``scan_top``, ``(N,)`` bool; the beams above it do not exist)."""
    if kind not in ("sides", "tops"):
        raise ValueError(f"depth_edge_points: kind must be 'sides' or 'tops', got {kind!r}")
    points = np.asarray(points_cam, dtype=np.float64)
    front = np.flatnonzero(points[:, 2] > 0)  # only these can be in view: the others are not projected
    uv, z = camera.project(points[front])
    seen = camera.in_view_mask(uv + 0.5, z)  # exactly the points depth_image puts in a pixel
    in_view = front[seen]
    if in_view.size == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    uv, z = uv[seen], z[seen]
    col = np.floor(uv[:, 0] + 0.5).astype(np.int64)
    row = np.floor(uv[:, 1] + 0.5).astype(np.int64)
    depth = _zbuffer(row, col, z, camera.height, camera.width)
    sideways = kind == "sides"
    if not sideways:  # the same test along the image columns: transpose, so that "left" is "above"
        depth, row, col = depth.T, col, row
    focal_along, focal_across = (camera.fx, camera.fy) if sideways else (camera.fy, camera.fx)
    band = np.ones((2 * _pixels(band_deg, focal_across) + 1, 1), np.uint8)
    if band_deg > 0 and sideways:  # farthest point within the band across the scan line: the line's depth there
        depth = cv2.dilate(depth, band)
    elif band_deg > 0:  # nearest point within the band across the column: a ring above or below that holds any of
        # the point's object is not a jump (the farthest would be, beside every side silhouette)
        empty = np.finfo(np.float32).max  # also what OpenCV's erosion pads the image border with
        depth = cv2.erode(np.where(depth > 0, depth, empty).astype(np.float32), band)
        depth[depth >= empty] = 0.0
    length = depth.shape[1]
    before, after = _nearest_along(depth > 0, row, col)  # each point's own pixel is occupied
    gap = _pixels(gap_deg, focal_along)
    has_before, has_after = col - before <= gap, after - col <= gap

    z_before = np.where(has_before, depth[row, np.maximum(before, 0)], 0.0)
    z_after = np.where(has_after, depth[row, np.minimum(after, length - 1)], 0.0)
    jump = (np.maximum(z_before, z_after) - z) / z
    weight = np.where(jump > min_relative_jump, np.minimum(jump, 1.0), 0.0)
    lost_before = ~has_before & (col >= gap) & has_after  # the scan line goes on inside the image, but without return
    if sideways:
        lost_after = ~has_after & (col < length - gap) & has_before
        lost = lost_before | lost_after
    else:  # nothing above: the sky (not below: the ground ends the scan there), except above the scan's top ring
        lost = lost_before & (True if scan_top is None else ~np.asarray(scan_top, bool)[in_view])
    weight = np.where(lost, 1.0, weight)

    edge = weight > 0
    return in_view[edge], weight[edge]


def depth_discontinuities(
    points_cam: np.ndarray,
    camera: PinholeCamera,
    *,
    band_deg: float = 0.15,
    gap_deg: float = 0.6,
    min_relative_jump: float = 0.3,
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates ``(m, 2)`` float64 and weights ``(m,)`` of the side silhouettes of ``points_cam``
    (:func:`depth_edge_points` with ``kind="sides"``)."""
    points = np.asarray(points_cam, dtype=np.float64)
    index, weight = depth_edge_points(points, camera, band_deg=band_deg, gap_deg=gap_deg,
                                      min_relative_jump=min_relative_jump)
    uv, _ = camera.project(points[index])
    return uv, weight


def scan_top_ring(xyz_lidar: np.ndarray, ring_deg: float = 1.0) -> np.ndarray:
    """``(N,)`` bool: the points of a spinning LiDAR's cloud (LiDAR frame, z up as in REP 103) within ``ring_deg`` of
    its highest elevation, the top ring, above which no beam exists."""
    xyz = np.asarray(xyz_lidar, dtype=np.float64)
    if len(xyz) == 0:
        return np.zeros(0, bool)
    elevation = np.degrees(np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1])))
    return elevation >= elevation.max() - ring_deg


def sample_bilinear(edges: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """``(m,)`` float32 bilinear values of the float32 map ``edges`` (``(H, W)``, e.g. an :func:`edge_map`) at the
    pixel coordinates ``uv`` (``(m, 2)``, ``m >= 1``; pixel centres at integers, as in the module docstring), the
    border replicated beyond the image (OpenCV's ``remap``, coordinates rounded to float32; more than its
    :data:`REMAP_MAX_SIDE` columns of coordinates are laid out in rows)."""
    m = len(uv)
    side = max(1, min(m, REMAP_MAX_SIDE))
    rows = -(-m // side)
    maps = np.zeros((2, rows * side), np.float32)
    maps[:, :m] = uv.T
    values = cv2.remap(edges, maps[0].reshape(rows, side), maps[1].reshape(rows, side), cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_REPLICATE)
    return values.reshape(-1)[:m]


def alignment_score(edges: np.ndarray, points_cam: np.ndarray, camera: PinholeCamera,
                    columns: tuple[float, float] | None = None) -> float:
    """Weighted mean of the edge map ``edges`` (``(H, W)``, from :func:`edge_map`) at the depth-edge points of
    ``points_cam`` (``(N, 3)``, camera frame); NaN when no point is in view or none is on a depth edge. With
    ``columns`` ``(u_min, u_max)`` only the depth-edge points with ``u_min <= u < u_max`` count (a region of the
    image, as the score gate's held-out strips use)."""
    edges = np.ascontiguousarray(edges, dtype=np.float32)
    if edges.shape != (camera.height, camera.width):
        raise ValueError(f"alignment_score: edges have shape {edges.shape}, the camera's image is "
                         f"{(camera.height, camera.width)} (H, W)")
    uv, weight = depth_discontinuities(points_cam, camera)
    if columns is not None:
        inside = (uv[:, 0] >= columns[0]) & (uv[:, 0] < columns[1])
        uv, weight = uv[inside], weight[inside]
    if weight.size == 0:
        return float("nan")
    return float(np.sum(weight * sample_bilinear(edges, uv)) / np.sum(weight))


def frame_scores(
    frames: Sequence[tuple[np.ndarray, np.ndarray]], camera: PinholeCamera, T_cam_lidar: np.ndarray,
    columns: tuple[float, float] | None = None, subset: Sequence[int] | None = None,
) -> np.ndarray:
    """``(n,)`` :func:`alignment_score` of each of ``frames`` (``(edge_map, xyz_lidar (n, 3))`` pairs, one camera)
    under ``T_cam_lidar`` (in the image ``columns`` only, when given); NaN where it is undefined, and on the frames
    outside ``subset`` when given (only those are scored)."""
    T = np.asarray(T_cam_lidar, dtype=np.float64)
    out = np.full(len(frames), np.nan)
    for i in range(len(frames)) if subset is None else subset:
        edges, xyz = frames[i]
        out[i] = alignment_score(edges, transform_points(T, np.asarray(xyz, dtype=np.float64)), camera, columns)
    return out


def drive_score(
    frames: Sequence[tuple[np.ndarray, np.ndarray]], camera: PinholeCamera, T_cam_lidar: np.ndarray
) -> float:
    """Mean :func:`frame_scores` over the frames where it is defined; NaN when it is defined for none."""
    scores = frame_scores(frames, camera, T_cam_lidar)
    defined = scores[np.isfinite(scores)]
    return float(defined.mean()) if defined.size else float("nan")
