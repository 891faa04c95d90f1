"""Pinhole camera with the OpenCV / ROS ``plumb_bob`` distortion model.

Conventions:

- Camera frame = optical frame: x right, y down, z forward (along the optical axis). Metres.
- Pixel coordinates ``(u, v)``: u to the right (column), v down (row), in pixels. As in OpenCV, pixel
  *centres* sit at integer coordinates: pixel ``(col, row)`` is centred on ``(u, v) = (col, row)`` and covers
  ``[col - 0.5, col + 0.5)``. ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (no skew).
- ``D = [k1, k2, p1, p2, k3]`` (``plumb_bob``, the OpenCV 5-coefficient model). On normalised coordinates
  ``(x, y) = (X/Z, Y/Z)`` with ``r2 = x^2 + y^2``::

      radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3
      xd = x radial + 2 p1 x y + p2 (r2 + 2 x^2)
      yd = y radial + p1 (r2 + 2 y^2) + 2 p2 x y
      u = fx xd + cx,  v = fy yd + cy

Fold-back. The polynomial is only a model of the lens near the image. Far outside the field of view the distorted
radius ``r * radial(r2)`` stops growing and turns back towards the centre (for RELLIS-3D's ``k1, k2 < 0`` it reaches
zero again at about 64 degrees off axis), so ``cv2.projectPoints`` happily puts such points *inside* the image.
This camera computes once the normalised radius^2 at which ``d(r * radial)/dr`` first reaches zero
(:attr:`PinholeCamera.max_r2`, ``inf`` when the polynomial never turns) and :meth:`PinholeCamera.project` returns
``NaN`` pixels for every point with ``r2 >= max_r2``; :meth:`PinholeCamera.in_view_mask` reports NaN pixels as
outside. (Tangential terms are not part of the guard; they are small wherever the radial guard passes.)

Boundary convention of :meth:`PinholeCamera.in_view_mask`: ``0 <= u < W`` and ``0 <= v < H``, so that
``floor(u), floor(v)`` is always a valid (column, row) index. (With centres at integers the exact footprint of the
image is ``[-0.5, W - 0.5)``; the half-pixel difference is deliberate, to keep floor-indexing safe.)

Resizing (:meth:`PinholeCamera.scaled`) uses the exact mapping for the OpenCV pixel-centre convention, which is also
what ``cv2.resize`` does: ``u' = (u + 0.5) * sx - 0.5``, i.e. ``fx' = fx * sx`` and ``cx' = (cx + 0.5) * sx - 0.5``
(likewise for y), with ``sx = W' / W``, ``sy = H' / H``. D is unchanged (it acts on normalised coordinates).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["PLUMB_BOB_MODELS", "PinholeCamera", "plumb_bob_coefficients"]

PLUMB_BOB_MODELS = ("plumb_bob", "")  # "" = unset, as some drivers leave it (with 5 or 0 coefficients)

_CHUNK = 32768  # elements per Newton chunk in PinholeCamera.undistort


@dataclass(frozen=True, eq=False)
class PinholeCamera:
    """Pinhole camera ``K`` (3x3), plumb_bob ``D`` (5,), image ``width`` x ``height`` pixels.

    K and D are stored as read-only float64 copies."""

    K: np.ndarray
    D: np.ndarray
    width: int
    height: int

    def __post_init__(self) -> None:
        K = np.array(self.K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"PinholeCamera: K must be a 3x3 matrix, got shape {K.shape}")
        if not np.all(np.isfinite(K)):
            raise ValueError(f"PinholeCamera: K must be finite, got {K.tolist()}")
        if K[0, 1] != 0 or K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
            raise ValueError(
                f"PinholeCamera: K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew), got {K.tolist()}"
            )
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(f"PinholeCamera: focal lengths must be positive, got fx={K[0, 0]}, fy={K[1, 1]}")
        D = np.array(self.D, dtype=np.float64)
        if D.size != 5 or D.ndim > 2 or (D.ndim == 2 and 1 not in D.shape):
            raise ValueError(
                f"PinholeCamera: D must hold the 5 plumb_bob coefficients [k1, k2, p1, p2, k3], got shape {D.shape}"
            )
        D = D.reshape(5)
        if not np.all(np.isfinite(D)):
            raise ValueError(f"PinholeCamera: D must be finite, got {D.tolist()}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
                raise ValueError(f"PinholeCamera: {name} must be a positive integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        K.setflags(write=False)
        D.setflags(write=False)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "D", D)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PinholeCamera):
            return NotImplemented
        return (
            self.width == other.width
            and self.height == other.height
            and np.array_equal(self.K, other.K)
            and np.array_equal(self.D, other.D)
        )

    __hash__ = None  # type: ignore[assignment]

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_intrinsics(
        cls, fx: float, fy: float, cx: float, cy: float, D: np.ndarray | list[float] | None, width: int, height: int
    ) -> PinholeCamera:
        """Camera from ``fx, fy, cx, cy`` (pixels), ``D`` (``None`` means no distortion) and the image size."""
        K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)
        return cls(K, np.zeros(5) if D is None else D, width, height)

    def scaled(self, width: int, height: int) -> PinholeCamera:
        """The camera of the same image resized to ``width`` x ``height`` (e.g. by ``cv2.resize``).

        Exact pixel-centre mapping ``u' = (u + 0.5) * sx - 0.5`` (see the module docstring); D unchanged."""
        sx = width / self.width
        sy = height / self.height
        return PinholeCamera.from_intrinsics(
            self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5, self.D, width, height
        )

    # ------------------------------------------------------------------ parameters
    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @cached_property
    def max_r2(self) -> float:
        """Normalised ``r^2`` below which the distorted radius ``r * radial(r^2)`` increases monotonically.

        The smallest positive root ``s`` of ``d(r * radial)/dr = 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3``; ``inf`` if none.
        """
        k1, k2, _, _, k3 = self.D
        roots = np.roots([7.0 * k3, 5.0 * k2, 3.0 * k1, 1.0]) if (k1 or k2 or k3) else np.array([])
        real = roots[np.abs(roots.imag) <= 1e-12 * np.maximum(1.0, np.abs(roots.real))].real
        positive = real[real > 0]
        return float(positive.min()) if positive.size else float("inf")

    # ------------------------------------------------------------------ model
    def distort(self, xn: np.ndarray, yn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """plumb_bob on normalised coordinates (broadcasting arrays) -> distorted normalised ``(xd, yd)`` float64.

        Pure polynomial: no fold-back guard here. Without distortion (all coefficients 0) the coordinates come back
        as they are (copies), without the polynomial (rectified images: KITTI's)."""
        x = np.asarray(xn, dtype=np.float64)
        y = np.asarray(yn, dtype=np.float64)
        if not self.D.any():
            return x.copy(), y.copy()
        k1, k2, p1, p2, k3 = self.D
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xy = x * y
        xd = x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy
        return xd, yd

    def undistort(
        self, xd: np.ndarray, yd: np.ndarray, iterations: int = 20, tol: float = 1e-12
    ) -> tuple[np.ndarray, np.ndarray]:
        """Inverse of :meth:`distort` by Newton's method (analytic 2x2 Jacobian), vectorised.

        Starts from the distorted coordinates and stops once every residual ``|distort(x, y) - (xd, yd)|`` is below
        ``tol`` (normalised units; 1e-12 is ~3e-9 px for RELLIS-3D) or after ``iterations``. Only meaningful inside
        the monotonic region (``r2 < max_r2``); three Newton steps suffice over the whole RELLIS-3D image."""
        xd, yd = np.broadcast_arrays(np.asarray(xd, dtype=np.float64), np.asarray(yd, dtype=np.float64))
        shape = xd.shape
        xd = xd.ravel()
        yd = yd.ravel()
        x = np.empty_like(xd)
        y = np.empty_like(yd)
        for start in range(0, xd.size, _CHUNK):  # cache-sized chunks: ~2.5x faster on full images
            sl = slice(start, start + _CHUNK)
            x[sl], y[sl] = self._undistort_flat(xd[sl], yd[sl], iterations, tol)
        return x.reshape(shape), y.reshape(shape)

    def _undistort_flat(
        self, xd: np.ndarray, yd: np.ndarray, iterations: int, tol: float
    ) -> tuple[np.ndarray, np.ndarray]:
        k1, k2, p1, p2, k3 = (float(c) for c in self.D)
        x = xd.copy()
        y = yd.copy()
        for _ in range(iterations):
            x2 = x * x
            y2 = y * y
            xy = x * y
            r2 = x2 + y2
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            ex = x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x2) - xd
            ey = y * radial + p1 * (r2 + 2.0 * y2) + 2.0 * p2 * xy - yd
            if not (np.any(np.abs(ex) > tol) or np.any(np.abs(ey) > tol)):
                break
            dradial = 2.0 * (k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2))  # 2 * d radial / d r2
            j11 = radial + x2 * dradial + 2.0 * p1 * y + 6.0 * p2 * x
            j12 = xy * dradial + 2.0 * p1 * x + 2.0 * p2 * y  # = j21
            j22 = radial + y2 * dradial + 6.0 * p1 * y + 2.0 * p2 * x
            det = j11 * j22 - j12 * j12
            x = x - (j22 * ex - j12 * ey) / det
            y = y - (j11 * ey - j12 * ex) / det
        return x, y

    def project(self, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project ``(N, 3)`` camera-frame points -> ``(uv (N, 2) float64, z (N,) float64)``, with distortion.

        No culling: the caller masks with ``z > 0`` (or uses :meth:`in_view_mask`). Points whose normalised radius^2
        is at or beyond :attr:`max_r2` (where plumb_bob folds back) get ``uv = NaN``; every other point with ``z > 0``
        matches ``cv2.projectPoints`` to float64 rounding. ``z == 0`` gives non-finite pixels."""
        P = np.asarray(points_cam)
        if P.ndim != 2 or P.shape[1] != 3:
            raise ValueError(f"project: points_cam must have shape (N, 3), got {P.shape}")
        P = P.astype(np.float64, copy=False)
        z = P[:, 2].copy()
        with np.errstate(divide="ignore", invalid="ignore"):
            x = P[:, 0] / z
            y = P[:, 1] / z
        xd, yd = self.distort(x, y)
        uv = np.empty((P.shape[0], 2), dtype=np.float64)
        uv[:, 0] = self.fx * xd + self.cx
        uv[:, 1] = self.fy * yd + self.cy
        with np.errstate(invalid="ignore"):
            folded = ~(x * x + y * y < self.max_r2)
        uv[folded] = np.nan
        return uv, z

    def in_view_mask(self, uv: np.ndarray, z: np.ndarray, margin_px: float = 0.0) -> np.ndarray:
        """Bool mask of points with ``z > 0`` and ``-margin <= u < W + margin``, ``-margin <= v < H + margin``.

        A positive ``margin_px`` widens the accepted area, a negative one shrinks it. NaN pixels (fold-back guard of
        :meth:`project`) are never inside."""
        uv = np.asarray(uv, dtype=np.float64)
        z = np.asarray(z, dtype=np.float64)
        m = float(margin_px)
        u = uv[..., 0]
        v = uv[..., 1]
        with np.errstate(invalid="ignore"):
            return (z > 0) & (u >= -m) & (u < self.width + m) & (v >= -m) & (v < self.height + m)

    def pixel_rays(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Unit direction vectors (camera frame, z > 0) of pixel coordinates ``u, v`` (undistorted by Newton).

        Output shape is ``broadcast(u, v).shape + (3,)``; for 1-D inputs that is ``(N, 3)``. Inverts :meth:`project`
        to far better than 1e-4 px over the whole image for RELLIS-3D's distortion."""
        u = np.asarray(u, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        xn, yn = self.undistort((u - self.cx) / self.fx, (v - self.cy) / self.fy)
        inv_norm = 1.0 / np.sqrt(xn * xn + yn * yn + 1.0)
        rays = np.empty(xn.shape + (3,), dtype=np.float64)
        rays[..., 0] = xn * inv_norm
        rays[..., 1] = yn * inv_norm
        rays[..., 2] = inv_norm
        return rays

    def pixel_grid_rays(self) -> np.ndarray:
        """``(H, W, 3)`` unit rays through every pixel centre: ``[row, col]`` is the ray of ``(u, v) = (col, row)``."""
        u = np.arange(self.width, dtype=np.float64)[None, :]
        v = np.arange(self.height, dtype=np.float64)[:, None]
        return self.pixel_rays(u, v)


def plumb_bob_coefficients(model: str, D: np.ndarray) -> np.ndarray:
    """The 5 plumb_bob coefficients ``[k1, k2, p1, p2, k3]`` of a distortion model and its coefficients.

    Accepted: ``plumb_bob`` with up to 5 coefficients (fewer are zero-padded; more are accepted when the extra ones
    are zero), or an empty model with 5 or 0 coefficients. Any other model raises ``ValueError``."""
    D = np.asarray(D, dtype=np.float64).reshape(-1)
    if model not in PLUMB_BOB_MODELS or (model == "" and D.size not in (0, 5)):
        raise ValueError(
            f"distortion model {model!r} with {D.size} coefficients is not supported "
            f"(expected plumb_bob with 5 coefficients k1 k2 p1 p2 k3)"
        )
    if D.size > 5 and np.any(D[5:]):
        raise ValueError(f"plumb_bob has 5 coefficients, got {D.size} with non-zero extras {D[5:].tolist()}")
    if not np.isfinite(D).all():
        raise ValueError(f"distortion coefficients are not finite: {D.tolist()}")
    out = np.zeros(5)
    out[: min(D.size, 5)] = D[:5]
    return out
