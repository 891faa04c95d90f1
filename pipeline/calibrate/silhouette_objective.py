"""The silhouette objective of the refinement (``calibrate.refine.objective: silhouette``): the drive's LiDAR
silhouettes on its image edges.

It is an :class:`pipeline.calibrate.objective.Objective`; conventions there (extrinsics ``T_cam_lidar``, BGR images
at native size, LiDAR-frame clouds, the gate's units). Pixels follow :mod:`pipeline.calibrate.edge_score`.

Search objective (:meth:`SilhouetteObjective.fixed`, :class:`FixedSilhouettes`). LiDAR silhouettes are found once,
at ``T_select`` (the start of a level of the search), by :func:`pipeline.calibrate.edge_score.depth_edge_points`: the
near side of depth jumps to the left and right (``sides``: trunks, poles, posts), above and below (``tops``: object
tops and the skyline, found between rings; the scan's top ring is not a top,
:func:`~pipeline.calibrate.edge_score.scan_top_ring`), or both (``calibrate.refine.silhouettes``). Keeping the points
fixed makes the objective a smooth function of the extrinsic (re-detecting them at every step makes it jump as
points enter and leave the test). Each unit's frames contribute their silhouette points whose pixel column at
``T_select`` lies in the unit's columns, an entry per (unit, frame) that has points. The objective of an extrinsic is
the mean over the entries of the weighted mean of the image's edge map ``exp(-d / sigma)`` (``d``: pixels to the
nearest Canny edge, :func:`~pipeline.calibrate.edge_score.edge_distance`; ``exp(-d^2 / (2 sigma^2))`` when
``smooth``, :func:`~pipeline.calibrate.edge_score.edge_fall_off`) at the silhouette points projected with it; a point
that leaves the image scores 0, so running out of view never pays.

Verdict score (:meth:`SilhouetteObjective.frame_scores`): the score gate's own,
:func:`pipeline.calibrate.edge_score.frame_scores` on the exponential edge maps at the gate's fall-off
(:func:`~pipeline.calibrate.edge_score.edge_sigma_px`), side silhouettes re-detected under each extrinsic.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from pipeline.calibrate.edge_score import (
    depth_edge_points,
    edge_distance,
    edge_fall_off,
    edge_sigma_px,
    frame_scores,
    sample_bilinear,
    scan_top_ring,
)
from pipeline.calibrate.gate import FrameScores, Unit
from pipeline.config import RefineConfig
from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import transform_points

__all__ = ["EdgeFrame", "edge_frames", "SilhouetteObjective", "FixedSilhouettes", "SilhouetteMemo", "FallOffMemo"]

KINDS = {"sides": ("sides",), "tops": ("tops",), "both": ("sides", "tops")}  # calibrate.refine.silhouettes
TOPS_GAP_DEG = 2.0  # neighbours above and below within this angle (beyond the ring spacing of 16-128 beam sensors)
TOPS_BAND_DEG = 0.3  # ... in a band this wide across (beyond the horizontal spacing of 0.1-0.2 deg)
BATCH_POINTS = 1_000_000  # FixedSilhouettes.many moves at most this many points at once (about 100 MB)
MEMO_EXTRINSICS = 8  # a SilhouetteMemo remembers the silhouettes found at this many extrinsics
FALL_OFF_MEMO_BYTES = 512 * 2**20  # a FallOffMemo keeps edge maps up to this size (4 maps of 12 frames at 1920 x 1200)
PAIRED_MARGIN_SIGMAS = 4.0  # the paired score's silhouettes lie this many fall-offs inside the image where found


@dataclass(frozen=True)
class EdgeFrame:
    """One frame prepared for the objective."""

    distance: np.ndarray  # (H, W) float32: pixels to the nearest image edge (inf without edges)
    xyz: np.ndarray  # (N, 3) float64 cloud in the LiDAR frame
    scan_top: np.ndarray  # (N,) bool: the cloud's top ring


def edge_frames(images: Sequence[np.ndarray], clouds_xyz: Sequence[np.ndarray]) -> list[EdgeFrame]:
    """The :class:`EdgeFrame` of each BGR image and its LiDAR-frame cloud."""
    frames = []
    for image, xyz in zip(images, clouds_xyz):
        cloud = np.asarray(xyz, dtype=np.float64)
        frames.append(EdgeFrame(edge_distance(image), cloud, scan_top_ring(cloud)))
    return frames


class SilhouetteObjective:
    """The silhouette objective of the module docstring on a drive's frames (``images``, ``clouds_xyz``), with the
    silhouettes of ``settings.silhouettes``."""

    def __init__(self, images: Sequence[np.ndarray], clouds_xyz: Sequence[np.ndarray], camera: PinholeCamera,
                 settings: RefineConfig):
        self.camera = camera
        self.frames = edge_frames(images, clouds_xyz)
        self.kinds = KINDS[settings.silhouettes]
        self.border_margin = settings.border_margin
        self._found = SilhouetteMemo(self.frames, camera, self.kinds)
        self._fall_offs = FallOffMemo(self.frames)

    def fixed(self, units: Sequence[Unit], T_select: np.ndarray, sigma_px: float,
              smooth: bool = False) -> FixedSilhouettes:
        """The search objective on ``units``, silhouettes found at ``T_select``, fall-off ``sigma_px`` (Gaussian
        profile when ``smooth``)."""
        return FixedSilhouettes(self.frames, self.camera, units, T_select, sigma_px, self.kinds,
                                "gaussian" if smooth else "exponential", self.border_margin * sigma_px, self._found,
                                self._fall_offs)

    def scores_at(self, T_select: np.ndarray) -> FrameScores:
        """The paired score (module docstring): each frame's search silhouettes found at ``T_select``, at least
        :data:`PAIRED_MARGIN_SIGMAS` fall-offs inside the image there, on the gate's exponential edge maps."""
        sigma_px = edge_sigma_px(self.camera)
        fixed: dict[tuple[float, float] | None, tuple[FixedSilhouettes, np.ndarray]] = {}

        def scores(T: np.ndarray, columns: tuple[float, float] | None = None,
                   subset: Sequence[int] | None = None) -> np.ndarray:  # scores every frame it kept: subset is moot
            if columns not in fixed:
                units = [Unit((i,), columns or (-np.inf, np.inf)) for i in range(len(self.frames))]
                f = FixedSilhouettes(self.frames, self.camera, units, T_select, sigma_px, self.kinds, "exponential",
                                     PAIRED_MARGIN_SIGMAS * sigma_px, self._found, self._fall_offs)
                fixed[columns] = (f, np.array([entry[0] for entry in f.entries], dtype=np.int64))
            f, frames = fixed[columns]
            out = np.full(len(self.frames), np.nan)
            if len(f):
                out[frames] = f.entry_scores(T)
            return out

        return scores

    def frame_scores(self, T: np.ndarray, columns: tuple[float, float] | None = None,
                     subset: Sequence[int] | None = None) -> np.ndarray:
        """``(frames,)`` the score gate's score of each frame under ``T`` (in the image ``columns`` only, when given);
        NaN where it is undefined and outside ``subset`` (frame indices; None: all), which alone is scored."""
        return frame_scores(self._gate_frames, self.camera, T, columns, subset)

    @cached_property
    def _gate_frames(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(edge_map, xyz_lidar)`` of each frame, the edge maps the score gate scores on."""
        sigma_px = edge_sigma_px(self.camera)
        return [(edge_fall_off(frame.distance, sigma_px), frame.xyz) for frame in self.frames]


class FixedSilhouettes:
    """The search objective of the module docstring on ``units`` of ``frames``, the silhouettes of ``kinds`` found at
    ``T_select``, on edge maps of fall-off ``sigma_px`` and ``profile`` ("exponential" or "gaussian")."""

    def __init__(self, frames: Sequence[EdgeFrame], camera: PinholeCamera, units: Sequence[Unit],
                 T_select: np.ndarray, sigma_px: float, kinds: tuple[str, ...], profile: str, margin_px: float = 0.0,
                 found: SilhouetteMemo | None = None, fall_offs: FallOffMemo | None = None):
        self.camera = camera
        self.entries: list[tuple[int, np.ndarray, np.ndarray]] = []  # (frame, xyz (m, 3), weights (m,))
        self.maps: dict[int, np.ndarray] = {}  # frame -> (H, W) float32 edge map
        found = SilhouetteMemo(frames, camera, kinds) if found is None else found
        fall_offs = FallOffMemo(frames, budget_bytes=0) if fall_offs is None else fall_offs
        depths = []
        for unit in units:
            for i in unit.frames:
                frame = frames[i]
                index, weight, silhouettes_cam = found(i, T_select)
                uv, _ = camera.project(silhouettes_cam)
                inside = (uv[:, 0] >= unit.columns[0]) & (uv[:, 0] < unit.columns[1])
                if margin_px > 0:
                    inside &= ((uv[:, 0] >= margin_px) & (uv[:, 0] <= camera.width - 1 - margin_px)
                               & (uv[:, 1] >= margin_px) & (uv[:, 1] <= camera.height - 1 - margin_px))
                if not inside.any():
                    continue
                self.entries.append((i, frame.xyz[index[inside]], weight[inside]))
                depths.append(silhouettes_cam[inside, 2])
                if i not in self.maps:
                    self.maps[i] = fall_offs(i, sigma_px, profile)
        self.median_depth = float(np.median(np.concatenate(depths))) if depths else float("nan")
        # every entry's points in one array, projected together (entry k: rows starts[k]:starts[k + 1])
        self._xyz = np.concatenate([xyz for _, xyz, _ in self.entries]) if self.entries else np.zeros((0, 3))
        self._starts = np.cumsum([0] + [len(xyz) for _, xyz, _ in self.entries])
        self._totals = [np.sum(weight) for _, _, weight in self.entries]  # each entry's weight, its scores' divisor

    def __len__(self) -> int:
        return len(self.entries)

    def entry_scores(self, T: np.ndarray) -> np.ndarray:
        """``(entries,)`` the weighted mean edge value of each entry's points under ``T``."""
        return self._entry_scores_many(np.asarray(T, dtype=np.float64)[None])[0]

    def __call__(self, T: np.ndarray) -> float:
        """The mean of :meth:`entry_scores`; NaN without entries."""
        return float(self.entry_scores(T).mean()) if self.entries else float("nan")

    def many(self, Ts: np.ndarray) -> np.ndarray:
        """``(k,)`` the objective under each of ``Ts`` (``(k, 4, 4)``), the same as calling it on each, projected
        together (at most :data:`BATCH_POINTS` points at once); NaN without entries."""
        Ts = np.asarray(Ts, dtype=np.float64).reshape(-1, 4, 4)
        if not self.entries:
            return np.full(len(Ts), np.nan)
        per_batch = max(1, BATCH_POINTS // len(self._xyz))
        scores = np.concatenate([self._entry_scores_many(Ts[start:start + per_batch])
                                 for start in range(0, len(Ts), per_batch)])
        return np.array([float(row.mean()) for row in scores])

    def _entry_scores_many(self, Ts: np.ndarray) -> np.ndarray:
        """``(k, entries)`` :meth:`entry_scores` under each of ``Ts`` (``(k, 4, 4)``): the points moved by every
        extrinsic in one product, projected and looked up in one call per entry."""
        k = len(Ts)
        points = np.matmul(self._xyz[None], Ts[:, :3, :3].transpose(0, 2, 1)) + Ts[:, None, :3, 3]
        uv, z = self.camera.project(points.reshape(-1, 3))
        in_view = self.camera.in_view_mask(uv + 0.5, z).reshape(k, -1)
        uv = uv.reshape(k, -1, 2)
        out = np.empty((k, len(self.entries)))
        for e, (i, _, weight) in enumerate(self.entries):
            rows = slice(self._starts[e], self._starts[e + 1])
            seen = in_view[:, rows]
            values = sample_bilinear(self.maps[i], uv[:, rows][seen]) if seen.any() else np.zeros(0)
            ends = np.cumsum(seen.sum(axis=1))  # candidate c's values: values[ends[c - 1]:ends[c]]
            for c in range(k):
                value = values[(ends[c - 1] if c else 0):ends[c]]
                out[c, e] = float(np.sum(weight[seen[c]] * value) / self._totals[e])
        return out


class SilhouetteMemo:
    """The silhouettes of ``kinds`` of each of ``frames`` found at an extrinsic, remembered for the
    :data:`MEMO_EXTRINSICS` extrinsics asked for last: the search's folds all start at one extrinsic, and a frame in
    several image strips is one frame."""

    def __init__(self, frames: Sequence[EdgeFrame], camera: PinholeCamera, kinds: tuple[str, ...]):
        self.frames, self.camera, self.kinds = frames, camera, kinds
        self._by_extrinsic: OrderedDict[bytes, dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]] = OrderedDict()

    def __call__(self, i: int, T_select: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Frame ``i``'s silhouettes at ``T_select``: indices into its cloud ``(m,)``, weights ``(m,)``, and the
        points in the camera frame there ``(m, 3)``."""
        key = np.asarray(T_select, dtype=np.float64).tobytes()
        found = self._by_extrinsic.setdefault(key, {})
        self._by_extrinsic.move_to_end(key)
        while len(self._by_extrinsic) > MEMO_EXTRINSICS:
            self._by_extrinsic.popitem(last=False)
        if i not in found:
            frame = self.frames[i]
            points_cam = transform_points(T_select, frame.xyz)
            index, weight = _silhouettes(points_cam, frame.scan_top, self.camera, self.kinds)
            found[i] = (index, weight, points_cam[index])
        return found[i]


class FallOffMemo:
    """The edge maps (:func:`~pipeline.calibrate.edge_score.edge_fall_off`) of ``frames`` per fall-off and profile,
    the most recently asked for kept within ``budget_bytes`` (:data:`FALL_OFF_MEMO_BYTES`): a refinement asks for the
    same four maps of a frame at every level start of its search and its folds."""

    def __init__(self, frames: Sequence[EdgeFrame], budget_bytes: int = FALL_OFF_MEMO_BYTES):
        self.frames, self.budget_bytes = frames, budget_bytes
        self._maps: OrderedDict[tuple[int, float, str], np.ndarray] = OrderedDict()
        self._bytes = 0

    def __call__(self, i: int, sigma_px: float, profile: str) -> np.ndarray:
        """``(H, W)`` float32 the edge map of frame ``i`` at fall-off ``sigma_px`` with ``profile``."""
        key = (i, float(sigma_px), profile)
        if key in self._maps:
            self._maps.move_to_end(key)
            return self._maps[key]
        edges = edge_fall_off(self.frames[i].distance, sigma_px, profile)
        edges.setflags(write=False)  # shared by every objective that asks for it
        if edges.nbytes <= self.budget_bytes:
            while self._bytes + edges.nbytes > self.budget_bytes:
                self._bytes -= self._maps.popitem(last=False)[1].nbytes
            self._maps[key] = edges
            self._bytes += edges.nbytes
        return edges


def _silhouettes(points_cam: np.ndarray, scan_top: np.ndarray, camera: PinholeCamera,
                 kinds: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Indices and weights of the silhouette points of the given kinds (a point on both counts with its larger
    weight)."""
    weights = np.zeros(len(points_cam))
    for kind in kinds:
        extra = {} if kind == "sides" else {"gap_deg": TOPS_GAP_DEG, "band_deg": TOPS_BAND_DEG, "scan_top": scan_top}
        index, weight = depth_edge_points(points_cam, camera, kind=kind, **extra)
        weights[index] = np.maximum(weights[index], weight)
    index = np.flatnonzero(weights > 0)
    return index, weights[index]
