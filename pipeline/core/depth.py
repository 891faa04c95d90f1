"""Sparse LiDAR depth images and their interpolation to the network input size (torch, device-agnostic).

This is the one depth projection of calibpipe: the CPU precompute, the batched projection on the training device
and the calibration loop all call it, so a depth image means the same thing everywhere.

Conventions
-----------
- Points are ``(N, 3)`` tensors in the camera *optical* frame (x right, y down, z forward, metres); see
  :mod:`pipeline.core.geometry`. Camera model = :class:`pipeline.core.camera.PinholeCamera`: ``K`` without skew and the
  OpenCV ``plumb_bob`` distortion ``D = [k1, k2, p1, p2, k3]``, evaluated with the same formula and operation order
  as :meth:`PinholeCamera.distort`.
- Pixel centres sit at integer coordinates (OpenCV): pixel ``(col, row)`` covers ``[col - 0.5, col + 0.5) x
  [row - 0.5, row + 0.5)``. A point with pixel coordinates ``(u, v)`` lands in pixel
  ``(col, row) = (floor(u + 0.5), floor(v + 0.5))``, i.e. ``round(u), round(v)`` with halves rounded up
  (``torch.round`` would round halves to even; it is not used).
- In-image test ("valid"): ``z > 0``, not folded back (below), and ``-0.5 <= u < W - 0.5``,
  ``-0.5 <= v < H - 0.5`` -- exactly the points whose rounded pixel exists. This is the exact image footprint named
  in :mod:`pipeline.core.camera`; :meth:`PinholeCamera.in_view_mask` tests ``[0, W)`` instead because it serves
  floor-indexing. The two agree exactly after the half-pixel shift: ``valid == cam.in_view_mask(uv + 0.5, z)``
  with ``uv, z = cam.project(points)`` (tested).
- Fold-back guard: as in :meth:`PinholeCamera.project`, a point whose normalised ``r^2 = (X/Z)^2 + (Y/Z)^2`` is not
  below the camera's ``max_r2`` (where ``r * radial(r^2)`` stops increasing and plumb_bob folds far-off-axis
  points back into the image) is invalid and gets ``uv = NaN`` from :func:`project_points`. ``max_r2`` is carried by
  :class:`CameraTensor` (``inf`` when the polynomial never turns).
- Z-buffer: when several points land in one pixel the *nearest* (smallest z) wins. LCCNet's code has no z-buffer
  (``depth[v, u] = z`` with NumPy fancy indexing keeps whichever point was written last in array order), so
  occluded background points can show through there; this is a deliberate deviation. Implemented as one
  ``scatter_reduce_(..., "amin", include_self=False)`` into a zero image (``"amax"`` for the ``near`` encoding
  below; no Python loop over points or frames).
- Value (:data:`DEPTH_ENCODINGS`, ``precompute.depth_encoding``), from the camera z (not the range) of the nearest
  point of the pixel; ``0`` is an empty pixel in both encodings:

  ``linear`` (LCCNet, the default)
      ``z / max_depth_m`` (default 80 m as LCCNet). **No clipping**, like LCCNet: a point beyond ``max_depth_m``
      gives a value above 1 (RELLIS-3D's Ouster reaches about 120 m). Clipping would make every far point look
      equally far (losing their order, which the z-buffer and the pooling below compare) and would change the
      input distribution of LCCNet's backbone; the network sees an unbounded but small positive value instead.
  ``near``
      ``1 - z / max_depth_m`` clipped to ``[0, 1]``: near points are large, so a max over a window keeps the
      nearest point (below). A point at or beyond ``max_depth_m`` gives 0 and looks like an empty pixel (it is
      still behind any nearer point of its pixel). Same linear scale as ``linear``, reversed, so that comparing the
      two isolates which point the pooling keeps; inverse depth (``min_depth / z``) would also change the
      resolution over depth (and need a minimum depth) and is not offered.

  The encoding is applied per point, inside the z-buffer and so **before** the interpolation below:
  ``linear`` scatters ``z / max_depth_m`` with ``amin``, ``near`` scatters ``max(0, 1 - z / max_depth_m)`` with
  ``amax``; both keep the nearest point of a pixel, and on an occupied pixel (nearest ``z < max_depth_m``)
  ``near == 1 - linear`` exactly (``1 - x`` rounds monotonically).
- dtype: the computation runs in the dtype of ``points_cam`` (float32 or float64) on its device; the camera
  parameters (held in float64) are cast to it. float64 reproduces :meth:`PinholeCamera.project` bit for bit;
  float32 is within about 2e-4 px of it over the RELLIS-3D image (a point that close to a pixel edge can change
  pixel).

Interpolation to the network input size (:func:`interpolate_depth`, :data:`INTERPOLATION_MODES`)
-----------------------------------------------------------------------------------------------
Sizes are ``(height, width)``. Zeros are "no point" but every pooling below treats them as ordinary values
(literal torch operators, no masking); the operators see the encoded values (above), whose effect is given for each
mode:

``maxpool``
    ``F.adaptive_max_pool2d``: output cell ``i`` takes the max over input rows ``[floor(i h/ĥ), ceil((i+1) h/ĥ))``
    (likewise columns). The paper defines stride ``h/ĥ`` and kernel ``h - (ĥ-1) h/ĥ`` "following the widely used
    adaptive max-pooling design" and cites ``torch.nn.AdaptiveMaxPool2d``; for an integer ratio both give kernel =
    stride = ``h/ĥ`` and are identical (tested against ``F.max_pool2d``). For a non-integer ratio (RELLIS-3D
    1200x1920 -> 256x512 is 4.6875 x 3.75) the literal formula has no integer stride; we follow the cited torch
    operator, whose windows are 5 or 6 rows (4 or 5 columns) wide -- an interpretation.
    With ``linear`` depth (``z / 80``, empty pixels 0) the max keeps the **farthest** point of each window (and 0
    only for an empty window): background wins over foreground, the opposite of a z-buffer. This is what the paper's
    max-pooling literally does and it is the default. With ``near`` the max keeps the **nearest** point of each
    window (a z-buffer over the window; 0 for a window that is empty or holds only points beyond ``max_depth_m``).
``avgpool``
    ``F.adaptive_avg_pool2d`` over the same windows, zeros included: the value is ``sum(z/80) / window_area``, i.e.
    diluted by the empty pixels (a window with one point at 0.5 among 15 empty pixels gives 0.03125). Literal
    average pooling; a mean over occupied pixels only would be an interpretation and is not implemented. With
    ``near``, for a window whose points are all nearer than ``max_depth_m``, the value is ``occupied / area`` minus
    the ``linear`` one (exact arithmetic): it grows with how many points the window holds and how near they are; no
    point is chosen over another.
``linear``
    ``F.interpolate(mode="bilinear", align_corners=False)`` (no antialias): what LCCNet's code does to its sparse
    depth image. When shrinking by more than 2 each output pixel samples only the 2x2 input pixels around its centre,
    so most points are dropped and the rest are blended with zeros. The blend is linear in the values, so with
    ``near`` (samples nearer than ``max_depth_m``) the output is the summed bilinear weight of the occupied samples
    minus the ``linear`` output: the same samples with the same weights, nearer ones larger.
``nearest``
    ``F.interpolate(mode="nearest-exact")``: each output pixel copies the input pixel whose centre is nearest to
    its own centre under the pixel-centre mapping ``u' = (u + 0.5) s - 0.5`` of :meth:`PinholeCamera.scaled`
    (the source index is ``floor((i + 0.5) h/ĥ)``). torch's legacy ``"nearest"`` (``floor(i h/ĥ)``, like
    ``cv2.INTER_NEAREST``) is shifted by up to half an input window towards the top-left and is not used.
    A copy, so the encoding only relabels the copied pixel: ``near == 1 - linear`` on occupied output pixels.
``none``
    No interpolation: the depth image is projected directly at the output size with the camera scaled to it
    (exact pixel-centre scaling ``fx' = fx s``, ``cx' = (cx + 0.5) s - 0.5``, as :meth:`PinholeCamera.scaled`),
    so ``interpolate_depth(..., "none")`` only accepts an input that already has the output size.
    :func:`network_depth` does the right thing for every mode. The z-buffer at the output size keeps each pixel's
    nearest point under either encoding, so ``near == 1 - linear`` on occupied pixels, as for ``nearest``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F

from pipeline.core.camera import PinholeCamera

__all__ = [
    "INTERPOLATION_MODES",
    "DEPTH_ENCODINGS",
    "DEFAULT_MAX_DEPTH_M",
    "CameraTensor",
    "project_points",
    "depth_image",
    "depth_images",
    "interpolate_depth",
    "network_depth",
]

INTERPOLATION_MODES = ("none", "maxpool", "avgpool", "linear", "nearest")
DEPTH_ENCODINGS = ("linear", "near")  #: the network depth value (module docstring); linear is LCCNet's
DEFAULT_MAX_DEPTH_M = 80.0  #: LCCNet's depth normalisation


def _max_r2_of(D: np.ndarray) -> float:
    """Fold-back radius^2 of plumb_bob coefficients ``D`` (the single definition lives in PinholeCamera)."""
    return PinholeCamera.from_intrinsics(1.0, 1.0, 0.0, 0.0, D, 1, 1).max_r2


@dataclass(frozen=True, eq=False)
class CameraTensor:
    """One camera, or a batch of cameras sharing one image size, as torch tensors.

    ``K`` is ``(3, 3)`` or ``(B, 3, 3)`` (no skew), ``D`` is ``(5,)`` or ``(B, 5)``, ``max_r2`` is ``()`` or ``(B,)``
    (the fold-back guard of :attr:`PinholeCamera.max_r2`; ``None`` computes it from ``D``). All are stored as
    float64 on ``K``'s device; a host copy of the parameters is kept so that unbatched (or uniform) cameras cost no
    device transfer per call. ``height`` and ``width`` are the image size in pixels."""

    K: torch.Tensor
    D: torch.Tensor
    max_r2: torch.Tensor | None
    height: int
    width: int
    _host: np.ndarray = field(init=False, repr=False)  # (B or 1, 10) float64
    _table: torch.Tensor = field(init=False, repr=False)  # (10, B or 1) float64 on the device

    def __post_init__(self) -> None:
        K = torch.as_tensor(self.K)
        device = K.device
        K = K.to(dtype=torch.float64)
        D = torch.as_tensor(self.D).to(device=device, dtype=torch.float64)
        if K.shape[-2:] != (3, 3) or K.ndim not in (2, 3):
            raise ValueError(f"CameraTensor: K must have shape (3, 3) or (B, 3, 3), got {tuple(K.shape)}")
        batched = K.ndim == 3
        if D.shape != ((K.shape[0], 5) if batched else (5,)):
            expected = f"({K.shape[0]}, 5)" if batched else "(5,)"
            raise ValueError(f"CameraTensor: D must have shape {expected} to match K, got {tuple(D.shape)}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
                raise ValueError(f"CameraTensor: {name} must be a positive integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        Kh = K.detach().cpu().numpy().reshape(-1, 3, 3)
        Dh = D.detach().cpu().numpy().reshape(-1, 5)
        if not (np.isfinite(Kh).all() and np.isfinite(Dh).all()):
            raise ValueError("CameraTensor: K and D must be finite")
        if (Kh[:, 0, 1] != 0).any() or (Kh[:, 1, 0] != 0).any() or (Kh[:, 2] != [0.0, 0.0, 1.0]).any():
            raise ValueError("CameraTensor: K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew)")
        if (Kh[:, 0, 0] <= 0).any() or (Kh[:, 1, 1] <= 0).any():
            raise ValueError("CameraTensor: focal lengths must be positive")
        if self.max_r2 is None:
            r2h = np.array([_max_r2_of(d) for d in Dh])
        else:
            r2 = torch.as_tensor(self.max_r2, dtype=torch.float64)
            if r2.shape != ((K.shape[0],) if batched else ()):
                raise ValueError(f"CameraTensor: max_r2 must have shape {'(B,)' if batched else '()'}, "
                                 f"got {tuple(r2.shape)}")
            r2h = r2.detach().cpu().numpy().reshape(-1)
            if not (r2h > 0).all():
                raise ValueError("CameraTensor: max_r2 must be positive (inf = no fold-back)")
        host = np.stack(
            [Kh[:, 0, 0], Kh[:, 1, 1], Kh[:, 0, 2], Kh[:, 1, 2], *Dh.T, r2h], axis=1
        ).astype(np.float64)
        host.setflags(write=False)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "D", D)
        object.__setattr__(self, "max_r2", torch.as_tensor(r2h if batched else r2h[0], dtype=torch.float64,
                                                           device=device))
        object.__setattr__(self, "_host", host)
        object.__setattr__(self, "_table", torch.as_tensor(host.T.copy(), device=device))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_camera(cls, cam: PinholeCamera, device: torch.device | str | None = None) -> CameraTensor:
        """Unbatched camera from a :class:`PinholeCamera` (its ``max_r2`` is carried over)."""
        return cls(torch.tensor(cam.K, dtype=torch.float64, device=device),
                   torch.tensor(cam.D, dtype=torch.float64, device=device),
                   torch.tensor(cam.max_r2, dtype=torch.float64), cam.height, cam.width)

    @classmethod
    def from_cameras(cls, cams: Sequence[PinholeCamera], device: torch.device | str | None = None) -> CameraTensor:
        """Batched camera (``B = len(cams)``) from cameras that share one image size."""
        cams = list(cams)
        if not cams:
            raise ValueError("CameraTensor.from_cameras: need at least one camera")
        sizes = {(c.width, c.height) for c in cams}
        if len(sizes) != 1:
            raise ValueError(f"CameraTensor.from_cameras: all cameras must share one image size, got {sorted(sizes)}")
        return cls(torch.as_tensor(np.stack([c.K for c in cams]), dtype=torch.float64, device=device),
                   torch.as_tensor(np.stack([c.D for c in cams]), dtype=torch.float64, device=device),
                   torch.tensor([c.max_r2 for c in cams], dtype=torch.float64), cams[0].height, cams[0].width)

    # ------------------------------------------------------------------ properties
    @property
    def batched(self) -> bool:
        return self.K.ndim == 3

    @property
    def batch_size(self) -> int | None:
        """``B`` for a batched camera, ``None`` for a single one."""
        return int(self.K.shape[0]) if self.batched else None

    @property
    def device(self) -> torch.device:
        return self.K.device

    @property
    def uniform(self) -> bool:
        """True when every camera of the batch has the same parameters (or the camera is unbatched)."""
        return bool((self._host == self._host[:1]).all())

    def to(self, device: torch.device | str) -> CameraTensor:
        return CameraTensor(self.K.to(device), self.D.to(device), self.max_r2.to(device), self.height, self.width)

    def camera(self, index: int) -> CameraTensor:
        """Unbatched camera ``index`` of a batch."""
        if not self.batched:
            raise ValueError("CameraTensor.camera: the camera is not batched")
        return CameraTensor(self.K[index], self.D[index], self.max_r2[index], self.height, self.width)

    def scaled(self, width: int, height: int) -> CameraTensor:
        """The camera(s) of the image resized to ``width`` x ``height``: ``fx' = fx sx``, ``cx' = (cx + 0.5) sx - 0.5``
        (likewise y), ``sx = W'/W``; D and max_r2 unchanged (same arithmetic as :meth:`PinholeCamera.scaled`)."""
        sx = width / self.width
        sy = height / self.height
        K = self.K.clone()
        K[..., 0, 0] = self.K[..., 0, 0] * sx
        K[..., 1, 1] = self.K[..., 1, 1] * sy
        K[..., 0, 2] = (self.K[..., 0, 2] + 0.5) * sx - 0.5
        K[..., 1, 2] = (self.K[..., 1, 2] + 0.5) * sy - 0.5
        return CameraTensor(K, self.D, self.max_r2, height, width)

    # ------------------------------------------------------------------ internals
    def _coefficients(self, batch_index: torch.Tensor | None, dtype: torch.dtype, device: torch.device) -> tuple:
        """The 10 parameters as Python floats (single or uniform camera) or per-point ``(P,)`` tensors."""
        if not self.batched or self.uniform:
            return tuple(float(c) for c in self._host[0])
        if batch_index is None:
            raise ValueError("a batched, non-uniform camera needs a batch_index")
        table = self._table.to(device=device, dtype=dtype)
        return tuple(table.index_select(1, batch_index).unbind(0))


# ---------------------------------------------------------------------- projection core
def _check_points(points_cam: torch.Tensor) -> torch.Tensor:
    if not isinstance(points_cam, torch.Tensor):
        raise TypeError(f"points_cam must be a torch.Tensor, got {type(points_cam).__name__}")
    if points_cam.ndim != 2 or points_cam.shape[1] != 3:
        raise ValueError(f"points_cam must have shape (N, 3), got {tuple(points_cam.shape)}")
    if points_cam.dtype not in (torch.float32, torch.float64):
        raise ValueError(f"points_cam must be float32 or float64, got {points_cam.dtype}")
    return points_cam


def _check_batch_index(batch_index: torch.Tensor, n: int, batch_size: int, device: torch.device) -> torch.Tensor:
    if not isinstance(batch_index, torch.Tensor) or batch_index.dtype != torch.long or batch_index.shape != (n,):
        raise ValueError(f"batch_index must be a ({n},) torch.long tensor, got "
                         f"{getattr(batch_index, 'dtype', type(batch_index).__name__)} "
                         f"{tuple(getattr(batch_index, 'shape', ()))}")
    if batch_index.device != device:
        raise ValueError(f"batch_index is on {batch_index.device}, points_cam on {device}")
    if n:
        lo, hi = (int(v) for v in torch.aminmax(batch_index))
        if lo < 0 or hi >= batch_size:
            raise ValueError(f"batch_index values must lie in [0, {batch_size}), got [{lo}, {hi}]")
    return batch_index


def _distorted_pixels(X, Y, Z, c) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """plumb_bob pixels ``(u, v)`` and normalised ``r2``.

    Same operations in the same order as PinholeCamera.distort/project (so float64 is bit-identical), written
    in place to save temporaries (about 15% of a frame); no fused multiply-add (``add_(alpha=)`` may use FMA)."""
    fx, fy, cx, cy, k1, k2, p1, p2, k3, _ = c
    x = X / Z
    y = Y / Z
    x2 = x * x
    y2 = y * y
    r2 = x2 + y2
    radial = r2 * k3  # 1 + r2 (k1 + r2 (k2 + r2 k3)), innermost first
    radial += k2
    radial *= r2
    radial += k1
    radial *= r2
    radial += 1.0
    xy = x * y
    xd = x.mul_(radial)  # xd = x radial + (2 p1) xy + p2 (r2 + 2 x^2)
    xd += xy * (2.0 * p1)
    x2 *= 2.0
    x2 += r2
    x2 *= p2
    xd += x2
    yd = y.mul_(radial)  # yd = y radial + p1 (r2 + 2 y^2) + (2 p2) xy
    y2 *= 2.0
    y2 += r2
    y2 *= p1
    yd += y2
    xy *= 2.0 * p2
    yd += xy
    u = xd.mul_(fx)
    u += cx
    v = yd.mul_(fy)
    v += cy
    return u, v, r2


def _in_image(u_shift, v_shift, r2, max_r2, width: int, height: int) -> torch.Tensor:
    """valid = not folded back and ``0 <= u + 0.5 < W``, ``0 <= v + 0.5 < H`` (NaN compares False)."""
    valid = r2 < max_r2
    valid &= u_shift >= 0
    valid &= u_shift < width
    valid &= v_shift >= 0
    valid &= v_shift < height
    return valid


def project_points(
    points_cam: torch.Tensor, camera: CameraTensor, batch_index: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Project ``(N, 3)`` camera-frame points -> ``(uv (N, 2), z (N,), valid (N,) bool)``, with distortion.

    Same numbers as :meth:`PinholeCamera.project` (in float64 bit for bit): no culling of ``uv``, ``uv = NaN`` for
    points at or beyond the fold-back radius. ``valid`` = ``z > 0``, not folded back, and inside the pixel footprint
    ``[-0.5, W - 0.5) x [-0.5, H - 0.5)`` (see the module docstring). A batched camera needs ``batch_index``
    (``(N,)`` long, frame of each point)."""
    points_cam = _check_points(points_cam)
    if camera.batched:
        if batch_index is None:
            raise ValueError("project_points: a batched camera needs batch_index")
        _check_batch_index(batch_index, points_cam.shape[0], camera.batch_size, points_cam.device)
    c = camera._coefficients(batch_index, points_cam.dtype, points_cam.device)
    X, Y, Z = points_cam.unbind(1)
    u, v, r2 = _distorted_pixels(X, Y, Z, c)
    valid = _in_image(u + 0.5, v + 0.5, r2, c[9], camera.width, camera.height)
    valid &= Z > 0
    folded = ~(r2 < c[9])
    uv = torch.stack([u, v], dim=1).masked_fill_(folded[:, None], float("nan"))
    return uv, Z.clone(), valid


def _scatter_depth(
    points_cam: torch.Tensor,
    camera: CameraTensor,
    batch_index: torch.Tensor | None,
    n_frames: int,
    max_depth_m: float,
    encoding: str,
) -> torch.Tensor:
    """``(n_frames * H * W,)`` z-buffered, encoded depth, one flat scatter_reduce for the whole batch (``amin`` of
    ``linear``, ``amax`` of ``near``: the nearest point either way)."""
    encoding = _check_encoding(encoding)
    ok = isinstance(max_depth_m, (int, float, np.integer, np.floating)) and not isinstance(max_depth_m, bool)
    if not (ok and np.isfinite(max_depth_m) and max_depth_m > 0):
        raise ValueError(f"max_depth_m must be a positive finite number, got {max_depth_m!r}")
    max_depth_m = float(max_depth_m)
    H, W = camera.height, camera.width
    device, dtype = points_cam.device, points_cam.dtype
    # drop the points behind the camera (and no-return zeros) before any arithmetic: about two thirds of a
    # 360-degree scan (RELLIS-3D Ouster example: 131,072 -> 42,598 points)
    keep = torch.nonzero(points_cam[:, 2] > 0).squeeze(1)
    pts = points_cam.index_select(0, keep)
    bidx = batch_index.index_select(0, keep) if batch_index is not None else None
    c = camera._coefficients(bidx, dtype, device)
    X, Y, Z = pts.unbind(1)
    u, v, r2 = _distorted_pixels(X, Y, Z, c)
    u += 0.5  # pixel of (u, v) = (floor(u + 0.5), floor(v + 0.5))
    v += 0.5
    valid = _in_image(u, v, r2, c[9], W, H)
    # scatter only the valid points (compacting is cheaper than routing the rest to a dummy cell)
    sel = torch.nonzero(valid).squeeze(1)
    # valid coordinates are >= 0, so truncation toward zero is floor
    flat = v.index_select(0, sel).to(torch.long)
    flat *= W
    flat += u.index_select(0, sel).to(torch.long)
    if bidx is not None:
        flat += bidx.index_select(0, sel) * (H * W)
    value = Z.index_select(0, sel) / max_depth_m
    if encoding == "near":
        value = value.neg_().add_(1.0).clamp_(min=0.0)  # 1 - z / max_depth_m, clipped to [0, 1] (z > 0)
    out = torch.zeros(n_frames * H * W, dtype=dtype, device=device)
    out.scatter_reduce_(0, flat, value, reduce="amin" if encoding == "linear" else "amax", include_self=False)
    return out


def depth_image(
    points_cam: torch.Tensor,
    camera: CameraTensor,
    max_depth_m: float = DEFAULT_MAX_DEPTH_M,
    encoding: str = "linear",
) -> torch.Tensor:
    """``(H, W)`` depth image of one frame: the nearest point of each pixel under ``encoding`` (``linear``:
    ``z / max_depth_m``; ``near``: ``1 - z / max_depth_m`` clipped to [0, 1]), 0 where no point lands."""
    points_cam = _check_points(points_cam)
    if camera.batched:
        raise ValueError("depth_image: expected an unbatched camera (use depth_images for a batch)")
    return _scatter_depth(points_cam, camera, None, 1, max_depth_m, encoding).view(camera.height, camera.width)


def depth_images(
    points_cam: torch.Tensor,
    batch_index: torch.Tensor,
    cameras: CameraTensor,
    max_depth_m: float = DEFAULT_MAX_DEPTH_M,
    encoding: str = "linear",
) -> torch.Tensor:
    """``(B, 1, H, W)`` depth images (values as :func:`depth_image`) of a ragged batch: ``points_cam`` ``(P, 3)``
    holds every frame's points, point ``i`` belongs to frame ``batch_index[i]`` (long, in ``[0, B)``, any order),
    ``cameras`` is batched (``B`` cameras of one image size). One flat ``scatter_reduce`` over ``B*H*W``; equal to B
    :func:`depth_image` calls."""
    points_cam = _check_points(points_cam)
    if not cameras.batched:
        raise ValueError("depth_images: expected a batched camera (CameraTensor.from_cameras)")
    B = cameras.batch_size
    _check_batch_index(batch_index, points_cam.shape[0], B, points_cam.device)
    return _scatter_depth(points_cam, cameras, batch_index, B, max_depth_m, encoding).view(
        B, 1, cameras.height, cameras.width)


# ---------------------------------------------------------------------- interpolation
def _check_encoding(encoding: str) -> str:
    if encoding not in DEPTH_ENCODINGS:
        raise ValueError(f"unknown depth encoding {encoding!r}; expected one of {', '.join(DEPTH_ENCODINGS)}")
    return encoding


def _check_mode(mode: str) -> str:
    if mode not in INTERPOLATION_MODES:
        raise ValueError(f"unknown interpolation mode {mode!r}; expected one of {', '.join(INTERPOLATION_MODES)}")
    return mode


def _check_size(out_size: Sequence[int]) -> tuple[int, int]:
    size = tuple(out_size)
    if len(size) != 2 or not all(isinstance(s, (int, np.integer)) and not isinstance(s, bool) and s > 0 for s in size):
        raise ValueError(f"out_size must be (height, width) positive integers, got {out_size!r}")
    return int(size[0]), int(size[1])


def interpolate_depth(depth: torch.Tensor, out_size: Sequence[int], mode: str) -> torch.Tensor:
    """Resize ``(B, 1, h, w)`` depth images to ``out_size = (ĥ, ŵ)`` with one of :data:`INTERPOLATION_MODES`
    (semantics in the module docstring). ``"none"`` returns ``depth`` itself and raises ``ValueError`` unless it
    already has the output size (project at the output size instead: :func:`network_depth`)."""
    mode = _check_mode(mode)
    size = _check_size(out_size)
    if not isinstance(depth, torch.Tensor) or depth.ndim != 4:
        raise ValueError(f"depth must be a (B, C, h, w) tensor, got shape {tuple(getattr(depth, 'shape', ()))}")
    if mode == "none":
        if tuple(depth.shape[-2:]) != size:
            raise ValueError(
                f"interpolation 'none' needs a depth image already at the output size {size}, got "
                f"{tuple(depth.shape[-2:])}: project with the camera scaled to the output size (network_depth)"
            )
        return depth
    if mode == "maxpool":
        return F.adaptive_max_pool2d(depth, size)
    if mode == "avgpool":
        return F.adaptive_avg_pool2d(depth, size)
    if mode == "linear":
        return F.interpolate(depth, size=size, mode="bilinear", align_corners=False)
    return F.interpolate(depth, size=size, mode="nearest-exact")


def network_depth(
    points_cam: torch.Tensor,
    batch_index: torch.Tensor | None,
    native_cameras: CameraTensor,
    out_size: Sequence[int],
    mode: str,
    max_depth_m: float = DEFAULT_MAX_DEPTH_M,
    encoding: str = "linear",
) -> torch.Tensor:
    """``(B, 1, ĥ, ŵ)`` network-input depth for every mode: project at the native camera resolution, encode
    (``encoding``, before any pooling) and :func:`interpolate_depth` to ``out_size = (ĥ, ŵ)``, or, for ``"none"``,
    project directly with the cameras scaled to ``out_size``. ``native_cameras`` batched with ``batch_index``, or
    unbatched with ``batch_index=None`` (one frame, ``B = 1``)."""
    mode = _check_mode(mode)
    h, w = _check_size(out_size)
    cameras = native_cameras.scaled(w, h) if mode == "none" else native_cameras
    if cameras.batched:
        if batch_index is None:
            raise ValueError("network_depth: a batched camera needs batch_index")
        depth = depth_images(points_cam, batch_index, cameras, max_depth_m, encoding)
    else:
        if batch_index is not None:
            raise ValueError("network_depth: batch_index given with an unbatched camera")
        depth = depth_image(points_cam, cameras, max_depth_m, encoding)[None, None]
    return interpolate_depth(depth, (h, w), mode)
