"""Evaluation of trained stages on the fixed test perturbations: single-stage and chained, per axis.

For a frame with perturbation ``H`` (``p_mis = H @ p_cam``) and predicted corrections ``C_1 .. C_k``, the residual is
``E = C_k @ ... @ C_1 @ H`` (identity = perfect). Errors are read off ``E`` with
:func:`pipeline.core.geometry.transform_error`:
absolute x, y, z offsets in cm and absolute roll, pitch, yaw (the XYZ Euler angles of ``E`` about the camera axes)
in degrees, the translation norm and the geodesic rotation angle. Statistics are per axis over frames (mean, median,
RMSE), their averages over the three axes as the paper prints them, and success rates (share of frames under
2.5 cm and 1°, and under 5 cm and 2°, on the translation norm and the geodesic angle). Every table also gives the
no-correction baseline (``E = H``) of the same perturbations. (LCCNet's printout indexes frames where it means axes;
here the statistics are computed over the stacked ``(n, 3)`` arrays.)

Frames whose perturbed cloud (``H @ p``) puts fewer than ``evaluate.min_points`` points into the native image are
left out of a table, as LCCNet skips them (:func:`points_in_view`; for the chain, by the widest range's perturbation);
``skipped_min_points`` counts them per table.

Chaining re-projects the cloud after each stage's correction (``p <- C_k @ p``) and renders a new depth image for the
next stage, as LCCNet's multi-range evaluation does, with the interpolation and depth encoding the models were
trained with (:func:`pipeline.core.depth.network_depth`); the RGB image is unchanged.
"""

from __future__ import annotations

import numpy as np
import torch
import zarr

from pipeline.config import PrecomputeConfig, StageRange
from pipeline.core.depth import CameraTensor, network_depth
from pipeline.core.geometry import ROTATION_AXES, TRANSLATION_AXES, keep_axes, transform_error
from pipeline.data import precompute as pc
from pipeline.data.inputs import NetworkInputs
from pipeline.learn.losses import quaternion_xyzw_to_matrix
from pipeline.learn.model.lccnet import LCCNet

AXES_T = TRANSLATION_AXES
AXES_R = ROTATION_AXES


def corrections(model: LCCNet, rgb: torch.Tensor, depth: torch.Tensor, batch_size: int) -> np.ndarray:
    """``(n, 4, 4)`` float64 predicted corrections ``C`` for RGB ``(n, 3, h, w)`` and depth ``(n, 1, h, w)``."""
    model.eval()
    out = []
    device = next(model.parameters()).device
    with torch.no_grad():
        for i in range(0, len(rgb), batch_size):
            pred = model(rgb[i : i + batch_size].to(device), depth[i : i + batch_size].to(device))
            C = torch.eye(4, dtype=torch.float64).repeat(len(pred["translation"]), 1, 1)
            C[:, :3, :3] = quaternion_xyzw_to_matrix(pred["quaternion_xyzw"].double().cpu())
            C[:, :3, 3] = pred["translation"].double().cpu()
            out.append(C.numpy())
    return np.concatenate(out) if out else np.zeros((0, 4, 4))


def residual_errors(E: np.ndarray) -> dict[str, np.ndarray]:
    """Per-frame absolute errors of residuals ``E (n, 4, 4)``: ``translation_cm (n, 3)``, ``rotation_deg (n, 3)``,
    ``translation_norm_cm (n,)``, ``geodesic_deg (n,)``."""
    readings = [transform_error(e) for e in E]
    return {
        "translation_cm": np.abs(np.array([r["translation_m"] for r in readings]).reshape(-1, 3)) * 100.0,
        "rotation_deg": np.abs(np.degrees(np.array([r["rpy_rad"] for r in readings]).reshape(-1, 3))),
        "translation_norm_cm": np.array([r["translation_norm_m"] for r in readings]) * 100.0,
        "geodesic_deg": np.degrees(np.array([r["rotation_angle_rad"] for r in readings])),
    }


def summarise(errors: dict[str, np.ndarray]) -> dict:
    """Statistics over frames, per axis (never over the first frames' vectors, LCCNet's printing slip)."""
    t, r = errors["translation_cm"], errors["rotation_deg"]
    n = len(t)

    def stats(values: np.ndarray) -> dict:
        if len(values) == 0:
            return {"mean": None, "median": None, "rmse": None}
        return {
            "mean": float(values.mean()),
            "median": float(np.median(values)),
            "rmse": float(np.sqrt((values**2).mean())),
        }

    out = {"frames": n}
    out["translation_cm"] = {axis: stats(t[:, i]) for i, axis in enumerate(AXES_T)}
    out["rotation_deg"] = {axis: stats(r[:, i]) for i, axis in enumerate(AXES_R)}
    out["mean_translation_cm"] = float(t.mean()) if n else None  # (x + y + z) / 3 of the mean absolute errors
    out["mean_rotation_deg"] = float(r.mean()) if n else None
    out["translation_norm_cm"] = stats(errors["translation_norm_cm"])
    out["geodesic_deg"] = stats(errors["geodesic_deg"])
    norm, angle = errors["translation_norm_cm"], errors["geodesic_deg"]
    out["success_2.5cm_1deg"] = float(np.mean((norm < 2.5) & (angle < 1.0))) if n else None
    out["success_5cm_2deg"] = float(np.mean((norm < 5.0) & (angle < 2.0))) if n else None
    return out


def chain(models: list[LCCNet], rgb: torch.Tensor, clouds: list[np.ndarray], H: np.ndarray, cameras: list,
          out_size: tuple[int, int], mode: str, max_depth_m: float, encoding: str, batch_size: int,
          axis_masks: list[np.ndarray] | None = None) -> list[np.ndarray]:
    """Residuals after each model of the chain (widest first): a list of ``(n, 4, 4)``, one per model; each depth
    image rendered at ``out_size`` with interpolation ``mode``, ``max_depth_m`` and ``encoding``.

    ``axis_masks`` (one per model, six booleans x, y, z, roll, pitch, yaw) restricts each model's corrections to
    its axes (:func:`pipeline.core.geometry.keep_axes`); None applies every correction whole."""
    E = H.copy()
    current = [((H[i][:3, :3] @ c.T.astype(np.float64)).T + H[i][:3, 3]) for i, c in enumerate(clouds)]
    results = []
    for k, model in enumerate(models):
        depth = torch.stack([
            network_depth(torch.from_numpy(c.astype(np.float32)), None, CameraTensor.from_camera(cam), out_size, mode,
                          max_depth_m, encoding)[0]
            for c, cam in zip(current, cameras)
        ]) if current else torch.zeros((0, 1, *out_size))
        C = corrections(model, rgb, depth, batch_size)
        if axis_masks is not None:
            C = keep_axes(C, axis_masks[k])
        E = np.einsum("nij,njk->nik", C, E)
        current = [(C[i][:3, :3] @ c.T).T + C[i][:3, 3] for i, c in enumerate(current)]
        results.append(E.copy())
    return results


def points_in_view(clouds: list[np.ndarray], H: np.ndarray, cameras: list) -> np.ndarray:
    """``(n,)`` int: how many points of each camera-frame cloud ``clouds[i]`` (``(m, 3)``) land in the image of
    ``cameras[i]`` once perturbed by ``H[i]`` (``p_mis = H @ p``; in view as :func:`pipeline.core.depth.depth_image`
    has it)."""
    counts = []
    for cloud, T, camera in zip(clouds, H, cameras):
        uv, z = camera.project((T[:3, :3] @ np.asarray(cloud, dtype=np.float64).T).T + T[:3, 3])
        counts.append(int(camera.in_view_mask(uv + 0.5, z).sum()))
    return np.array(counts, dtype=np.int64)


def evaluate_models(inputs: NetworkInputs, source: zarr.Group, stages: list[StageRange], models: list[LCCNet],
                    settings: PrecomputeConfig, batch_size: int, min_points: int = 0) -> dict:
    """``metrics.json`` of the evaluate stage: each model on its own range's test perturbations (``single``) and the
    chain of all of them from the widest range's (``chain``: the residual after each), beside no correction; frames
    with fewer than ``min_points`` perturbed points in view are left out (module docstring).

    ``stages`` and ``models`` are in chain order (widest first); ``source`` is the ingest store (native cameras) and
    ``settings`` the precompute section (network input size, interpolation, depth range and encoding)."""
    rows = inputs.rows("test")
    rgb = inputs.rgb(rows)
    clouds = inputs.clouds(rows)
    store_cameras = pc.StoreCameras(source)
    cameras = [store_cameras.camera(int(frame)) for frame in inputs.frames(rows)]
    metrics: dict = {"frames": int(len(rows)), "widest": stages[0].name, "min_points": min_points,
                     "skipped_min_points": {}, "single": {}, "chain": {}}
    for stage, model in zip(stages, models):
        H = inputs.perturbation_matrices(stage.name, "test")
        keep = points_in_view(clouds, H, cameras) >= min_points
        metrics["skipped_min_points"][stage.name] = int((~keep).sum())
        rows_kept = torch.from_numpy(keep)
        C = corrections(model, rgb[rows_kept], inputs.depth(stage.name, "test")[rows_kept], batch_size)
        metrics["single"][stage.name] = {"baseline": summarise(residual_errors(H[keep])),
                                         "model": summarise(residual_errors(np.einsum("nij,njk->nik", C, H[keep])))}
    H = inputs.perturbation_matrices(stages[0].name, "test")
    keep = points_in_view(clouds, H, cameras) >= min_points
    metrics["skipped_min_points"]["chain"] = int((~keep).sum())
    kept = np.flatnonzero(keep)
    H = H[keep]
    residuals = chain(models, rgb[torch.from_numpy(keep)], [clouds[i] for i in kept], H, [cameras[i] for i in kept],
                      (settings.input_height, settings.input_width), settings.interpolation, settings.max_depth_m,
                      settings.depth_encoding, batch_size)
    metrics["chain"]["baseline"] = summarise(residual_errors(H))
    for stage, E in zip(stages, residuals):
        metrics["chain"][f"after_{stage.name}"] = summarise(residual_errors(E))
    return metrics
