"""Calibrating one logged drive: select its frames, estimate with the trained chain, gate, write the report.

The steps, each its own module: :mod:`~pipeline.calibrate.selection` reads the drive and picks the frames;
:mod:`~pipeline.calibrate.estimate` runs the chain on them and combines the results;
:mod:`~pipeline.calibrate.observability` finds, at the initial guess (where the frames were chosen to have points in
view), the axes the drive's edges do not constrain, which keep the initial guess whatever the chain proposed (only
with ``calibrate.hold_unobserved``, off by default);
:mod:`~pipeline.calibrate.gate` scores the initial guess, the refinement and parts of it on the drive's own edges and
**keeps the initial guess** (with a warning in the report) unless one of them scores clearly higher on held-out
frames (``calibrate.min_score_gain``, ``calibrate.min_score_t``): a refinement never silently ends worse than where it
started; :mod:`~pipeline.calibrate.overlays` and :mod:`~pipeline.calibrate.report` write what a person checks.

Conventions (:mod:`pipeline.core.geometry`): the estimate is ``T_cam_lidar`` (LiDAR points into the camera optical
frame), metres and radians inside, cm and degrees in the report. Files written for a report path ``.../NAME.json``:
``NAME_overlay_K.png``, then ``NAME.json`` itself, last and atomically: a report that exists is complete.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch

from pipeline.calibrate.axis_hold import hold
from pipeline.calibrate.chain import ModelChain
from pipeline.calibrate.drive_refinement import refine_on_drive
from pipeline.calibrate.estimate import beyond_widest_range, estimate
from pipeline.calibrate.gate import drive_frames, gate_drive
from pipeline.calibrate.observability import drive_observability, unobserved_warnings
from pipeline.calibrate.overlays import write_overlays
from pipeline.calibrate.report import build_report, correction_section
from pipeline.calibrate.selection import select_frames
from pipeline.calibrate.user_inputs import CalibrationError, DriveOptions
from pipeline.calibrate.views import count_views
from pipeline.config import CalibrateConfig
from pipeline.core.atomic_files import write_json_atomic

__all__ = ["calibrate_drive"]


def calibrate_drive(drive: Path, report_path: Path, chain: ModelChain | None, settings: CalibrateConfig,
                    options: DriveOptions, device: torch.device) -> dict:
    """Calibrate one drive (``chain`` None: the refinement alone, from the initial guess); writes the overlays and
    ``report_path``; returns the report."""
    started = time.perf_counter()
    selection = select_frames(drive, settings, options)
    if chain is None and not settings.refine.enabled:
        raise CalibrationError("nothing to calibrate with: no trained models (--no-chain) and calibrate.refine.enabled "
                               "is false")
    chain_estimate = estimate(selection, chain, settings) if chain is not None else None
    scoring = time.perf_counter()
    camera, T_initial = selection.camera, selection.T_initial
    T_chain = chain_estimate.mean.T if chain_estimate is not None else None
    proposed = correction_section(T_initial, T_chain if T_chain is not None else T_initial)
    seen, refinement = None, None
    if settings.refine.enabled:
        refined = refine_on_drive(selection.images, selection.clouds_xyz, selection.used_scan_times_ns(), camera,
                                  T_initial, T_chain, settings, proposed if chain is not None else None)
        refinement, gate, gate_warnings, views = refined.refinement, refined.gate, refined.warnings, refined.views
        seen = refinement.at_optimum, refinement.constrained
    else:
        views = count_views(selection.clouds_xyz, selection.used_scan_times_ns(), settings.views)
        groups = views.groups
        frames = drive_frames(selection.images, selection.clouds_xyz, camera)
        T_proposed = T_chain
        if settings.hold_unobserved:  # 73 scorings of the drive: about 10x the gate's cost, so only when asked for
            observability = drive_observability(selection.images, selection.clouds_xyz, camera, T_initial, groups)
            seen = observability, observability.observable(settings.max_axis_std_cm / 100.0,
                                                           np.deg2rad(settings.max_axis_std_deg))
            T_proposed = hold(T_initial, T_chain, seen[1])
        gate, gate_warnings = gate_drive(frames, groups, views.summary(), camera, T_initial, T_proposed,
                                         settings.min_score_gain, settings.min_score_t)
    warnings = (selection.warnings + (chain_estimate.warnings if chain_estimate else [])
                + (unobserved_warnings(seen, proposed, settings) if refinement is None else []) + gate_warnings
                + (beyond_widest_range(chain, proposed) if chain is not None else []))
    score_s = time.perf_counter() - scoring
    overlays = write_overlays(report_path, selection.images, selection.clouds_xyz, selection.camera,
                              selection.T_initial, gate.T, gate.choice is not None, T_chain)
    runtime = {"read": round(selection.read_s, 3),
               "estimate": round(chain_estimate.seconds, 3) if chain_estimate else 0.0,
               "refine": round(refinement.seconds, 3) if refinement else 0.0,
               "score": round(score_s, 3), "total": round(time.perf_counter() - started, 3)}
    report = build_report(drive, selection, views, chain, chain_estimate, gate, seen, refinement, overlays, warnings,
                          runtime, str(device))
    write_json_atomic(report_path, report)
    return report
