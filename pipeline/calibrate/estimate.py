"""The chain's estimate on a drive: every selected frame through the trained chain, combined robustly on SE(3).

Per frame the chain refines the initial guess (:meth:`pipeline.calibrate.chain.ModelChain.refine`); the per-frame
``T_cam_lidar`` are combined by :func:`pipeline.core.se3_stats.robust_mean_se3` (outlier frames rejected, per-axis
spread of the inliers, cm and degrees).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from pipeline.calibrate.chain import ModelChain
from pipeline.calibrate.selection import DriveSelection
from pipeline.config import CalibrateConfig
from pipeline.core.se3_stats import RobustEstimate, robust_mean_se3


@dataclass
class ChainEstimate:
    per_frame: np.ndarray  # (n, 4, 4) T_cam_lidar of each used frame after the chain
    mean: RobustEstimate  # the robust combination: T, inliers, spreads, inlier fraction
    warnings: list[str]  # the axes no model moves
    seconds: float


def estimate(selection: DriveSelection, chain: ModelChain, settings: CalibrateConfig) -> ChainEstimate:
    """Run ``chain`` on the selected frames from the initial guess and combine the results."""
    started = time.perf_counter()
    warnings = []
    held = chain.held_axes
    if held:
        warnings.append(
            f"no model of the chain learned {', '.join(held)} on its validation set (calibrate.min_axis_gain "
            f"= {settings.min_axis_gain:g}); {'they keep' if len(held) > 1 else 'it keeps'} the initial guess"
        )
    per_frame = chain.refine(selection.images, selection.clouds_xyz, selection.camera, selection.T_initial,
                             settings.batch_size)
    mean = robust_mean_se3(per_frame, outlier_sigmas=settings.outlier_sigmas)
    return ChainEstimate(per_frame, mean, warnings, time.perf_counter() - started)


def beyond_widest_range(chain: ModelChain, proposed: dict) -> list[str]:
    """A warning when the proposed correction (a :func:`~pipeline.calibrate.report.correction_section`) is larger on
    some axis than the widest range the chain was trained on; none otherwise."""
    widest = chain.widest
    if (max(np.abs(proposed["translation_cm"])) > widest.max_translation_m * 100.0
            or max(np.abs(proposed["rotation_deg"])) > widest.max_rotation_deg):
        return [f"the proposed correction exceeds the widest trained range ({widest.stage}): the initial guess "
                "may be farther off than the models were trained for"]
    return []
