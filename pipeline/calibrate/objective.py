"""The refinement's objective as a seam: what :mod:`pipeline.calibrate.refine` asks of it, and the registry that
``calibrate.refine.objective`` chooses from.

The search, the curvature and the held-out verdict of the refinement see the drive only through an
:class:`Objective`, built once per drive from its frames by :func:`drive_objective`. Conventions: an extrinsic ``T``
is ``T_cam_lidar`` (``(4, 4)``, LiDAR points into the camera optical frame, :mod:`pipeline.core.geometry`); images
are the drive's BGR ``(H, W, 3)`` uint8 frames at the camera's native size and clouds ``(n, 3)`` in the LiDAR frame,
one of each per frame; units are the gate's held-out units (:class:`pipeline.calibrate.gate.Unit`: frame indices
and the image columns ``[u_min, u_max)`` that count); scores are higher for a better alignment.

- :meth:`Objective.fixed` gives the function the search climbs (:class:`FixedObjective`): whatever the objective
  selects from the drive (the silhouette points, say) is chosen once, at ``T_select``, so that it is a smooth
  function of the extrinsic; ``sigma_px`` is the level's fall-off in pixels (the pyramid of
  :func:`pipeline.calibrate.refine.search`), and ``smooth`` asks for a version twice differentiable at its optimum,
  for the curvature (:func:`pipeline.calibrate.refine.measure_observability`).
- :meth:`Objective.frame_scores` is the verdict's score (:func:`pipeline.calibrate.gate.decide_held_out`): per frame
  under ``T``, its selection made again at ``T`` as for any candidate, so that the verdict does not share the
  search's fixed choice.

Adding an objective: one module with a class whose ``__init__(images, clouds_xyz, camera, settings)`` (``settings``:
the :class:`~pipeline.config.RefineConfig`) builds an :class:`Objective`, its name in :data:`OBJECTIVES`, and the same
name among the values of ``RefineConfig.objective`` (pipeline/config/schema.py). The one objective so far is
:class:`pipeline.calibrate.silhouette_objective.SilhouetteObjective` (``silhouette``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from pipeline.calibrate.gate import FrameScores, Unit
from pipeline.calibrate.silhouette_objective import SilhouetteObjective
from pipeline.config import RefineConfig
from pipeline.core.camera import PinholeCamera

__all__ = ["FixedObjective", "Objective", "OBJECTIVES", "drive_objective"]


class FixedObjective(Protocol):
    """An objective with its selection fixed (:meth:`Objective.fixed`): a function of the extrinsic to maximise."""

    median_depth: float  # median camera-frame depth of what it measures at T_select, metres (NaN without entries)

    def __len__(self) -> int:
        """Its entries: the independent parts (a frame, or a unit's part of one) it is the mean of; 0: nothing to
        measure."""

    def entry_scores(self, T: np.ndarray) -> np.ndarray:
        """``(len(self),)`` each entry's score under ``T`` (their spread over the entries is the objective's
        noise)."""

    def __call__(self, T: np.ndarray) -> float:
        """The mean of :meth:`entry_scores` under ``T``; NaN without entries."""

    def many(self, Ts: np.ndarray) -> np.ndarray:
        """``(k,)`` the objective under each of ``Ts`` (``(k, 4, 4)``), as calling it on each (the coarse grid's
        candidates, scored together)."""


class Objective(Protocol):
    """A drive's refinement objective (the module docstring)."""

    camera: PinholeCamera  # the drive's camera, native size

    def fixed(self, units: Sequence[Unit], T_select: np.ndarray, sigma_px: float,
              smooth: bool = False) -> FixedObjective:
        """The objective on ``units``, its selection made at ``T_select``, at the fall-off ``sigma_px`` (pixels);
        ``smooth``: twice differentiable at its optimum, for the curvature."""

    def frame_scores(self, T: np.ndarray, columns: tuple[float, float] | None = None,
                     subset: Sequence[int] | None = None) -> np.ndarray:
        """``(frames,)`` the verdict's score of each frame under ``T`` (within the image ``columns`` only, when given),
        its selection made at ``T``; NaN where it is undefined, and outside ``subset`` (frame indices; None: all)
        when given: only those need scoring."""

    def scores_at(self, T_select: np.ndarray) -> FrameScores:
        """A score like :meth:`frame_scores` whose selection is made once, at ``T_select``, for every extrinsic it
        scores: the paired comparison of two nearby extrinsics (each axis's held-out test,
        ``calibrate.refine.axis_verdict: paired``) without the noise of selecting twice."""


OBJECTIVES: dict[str, Callable[[Sequence[np.ndarray], Sequence[np.ndarray], PinholeCamera, RefineConfig],
                               Objective]] = {"silhouette": SilhouetteObjective}


def drive_objective(images: Sequence[np.ndarray], clouds_xyz: Sequence[np.ndarray], camera: PinholeCamera,
                    settings: RefineConfig) -> Objective:
    """The objective ``calibrate.refine.objective`` names (:data:`OBJECTIVES`) on a drive's frames."""
    return OBJECTIVES[settings.objective](images, clouds_xyz, camera, settings)
