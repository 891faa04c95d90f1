"""Measurement: which scores see an offset error on real KITTI views (a script, not a test; figures for
docs/results.md, issue 30).

At the truth of a benchmark drive (``eval_refine_real.build_drive``: ``claim 1-12``, ``claim 9-20``), each score is
evaluated per view at the truth and with an offset error of +-2, 4 and 8 cm along the directions the refinement
searches (:func:`pipeline.calibrate.refine.search_directions`: the sideways offset with the turn that keeps the point
at the median depth in place, the vertical likewise, the forward one alone). Printed per score and offset: the t over
the views of the loss (the score at the truth less the mean of the two scores at +-c), the statistic the held-out
verdict asks >= 3 of. A score that sees the offset has a large positive t; 0 is blind.

Scores (``T_select``: where the silhouettes are found):

- ``search Nx at truth``: the search objective (:meth:`SilhouetteObjective.fixed`, both silhouette kinds, the
  exponential edge map at N times the gate's fall-off), silhouettes found at the truth;
- ``search 1x at truth, margin``: the same, only silhouettes 4 fall-offs inside the image
  (``PAIRED_MARGIN_SIGMAS``, the per-axis verdict's paired score): a silhouette at the border leaves the image under
  any move and scores 0 there, a loss in every direction that says nothing of the offset;
- ``search 1x at guess k, margin``: found at the benchmark's guess ``k`` instead (as the verdict finds them at a
  fold's result, not at the truth);
- ``verdict``: the refinement's verdict score (the score gate's side silhouettes, found again under each extrinsic);
- ``NMI``: normalised mutual information of the LiDAR intensity and the image grey level at the projected points
  (32 x 32 bins; the PCDs' intensity), the intensity term of direct methods.

    .venv/bin/python tests/benchmarks/offset_evidence.py --drive "claim 1-12" --beams 64    # about 1 min
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from pipeline.calibrate.axis_hold import moved
from pipeline.calibrate.edge_score import edge_sigma_px, sample_bilinear
from pipeline.calibrate.gate import Unit
from pipeline.calibrate.objective import drive_objective
from pipeline.calibrate.silhouette_objective import PAIRED_MARGIN_SIGMAS, FixedSilhouettes
from pipeline.config import RefineConfig
from pipeline.core.geometry import transform_points
from pipeline.io.pcd import read_pcd

sys.path.insert(0, str(Path(__file__).resolve().parent))
import eval_refine_real as bench  # noqa: E402

OFFSETS_CM = (2, 4, 8)
NMI_BINS = 32


def normalised_mutual_information(a: np.ndarray, b: np.ndarray, a_range: tuple[float, float],
                                  b_range: tuple[float, float]) -> float:
    """``(H(a) + H(b)) / H(a, b)`` of two samples over :data:`NMI_BINS` bins each (1 independent, 2 identical)."""
    joint, _, _ = np.histogram2d(a, b, bins=NMI_BINS, range=[a_range, b_range])
    p = joint / joint.sum()

    def entropy(q: np.ndarray) -> float:
        q = q[q > 0]
        return float(-np.sum(q * np.log(q)))

    return (entropy(p.sum(axis=1)) + entropy(p.sum(axis=0))) / entropy(p)


def loss_t(score, T_true: np.ndarray, axis: int, cm: float, depth_m: float) -> float:
    """The t over views of ``score(T_true) - mean(score(T_true moved by +-cm on axis))`` (the module docstring)."""
    here = score(T_true)
    losses = []
    for sign in (1.0, -1.0):
        delta = np.zeros(6)
        delta[axis] = sign * cm / 100.0
        if axis == 0:
            delta[4] = -delta[0] / depth_m
        if axis == 1:
            delta[3] = delta[1] / depth_m
        losses.append(here - score(moved(T_true, delta)))
    loss = np.mean(losses, axis=0)
    loss = loss[np.isfinite(loss)]
    return float(loss.mean() / (loss.std(ddof=1) / np.sqrt(len(loss))))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--drive", default="claim 1-12", choices=("claim 1-12", "claim 9-20"))
    parser.add_argument("--beams", type=int, default=64, choices=(64, 32, 16))
    parser.add_argument("--guess", type=int, default=1, help="the benchmark's guess to find silhouettes at")
    parser.add_argument("--realdata", type=Path, default=bench.REPO.parent / "shared" / "realdata")
    args = parser.parse_args()
    first, last = (int(v) for v in args.drive.split()[1].split("-"))
    with tempfile.TemporaryDirectory() as tmp:
        drive = bench.build_drive(args.drive, args.realdata, Path(tmp), "order", lambda: None)
    keep = [bench.thin(rings, drive.native, args.beams) for rings in drive.rings]
    clouds = [cloud[k] for cloud, k in zip(drive.clouds, keep)]
    source = args.realdata / bench.CLAIM
    stems = sorted(p.stem for p in (source / "pcd").glob("*.pcd"))[first - 1:last]
    intensities = []
    for stem, cloud, k in zip(stems, drive.clouds, keep):
        pcd = read_pcd(source / "pcd" / f"{stem}.pcd")
        returned = np.any(pcd.points != 0, axis=1)  # the selection's clouds: the file's points less the origin's
        if not np.allclose(pcd.points[returned], cloud, atol=1e-4):
            raise SystemExit(f"{stem}.pcd: the selection's cloud is not the file's points in order")
        intensities.append(pcd.intensity[returned][k])
    camera, T_true = drive.camera, drive.T_true
    greys = [cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.float32) for image in drive.images]
    top = max(float(np.percentile(np.concatenate(intensities), 99.5)), 1e-6)

    def nmi(T: np.ndarray) -> np.ndarray:
        out = []
        for xyz, intensity, grey in zip(clouds, intensities, greys):
            uv, z = camera.project(transform_points(T, xyz))
            seen = camera.in_view_mask(uv + 0.5, z)
            out.append(normalised_mutual_information(np.clip(intensity[seen], 0, top), sample_bilinear(grey, uv[seen]),
                                                     (0.0, top), (0.0, 256.0)))
        return np.array(out)

    objective = drive_objective(drive.images, clouds, camera, RefineConfig())
    units = [Unit((i,)) for i in range(len(clouds))]
    sigma = edge_sigma_px(camera)
    margin = PAIRED_MARGIN_SIGMAS * sigma
    T_guess = moved(T_true, bench.guess(args.drive, args.guess))
    scores = {f"search {m:g}x at truth": objective.fixed(units, T_true, m * sigma).entry_scores for m in (2, 1, 0.5)}
    scores["search 1x at truth, margin"] = FixedSilhouettes(objective.frames, camera, units, T_true, sigma,
                                                            objective.kinds, "exponential", margin).entry_scores
    scores[f"search 1x at guess {args.guess}, margin"] = FixedSilhouettes(
        objective.frames, camera, units, T_guess, sigma, objective.kinds, "exponential", margin).entry_scores
    scores["verdict"] = objective.frame_scores
    scores["NMI"] = nmi
    depth = objective.fixed(units, T_true, sigma).median_depth
    print(f"{args.drive}, {args.beams} beams, {len(clouds)} views, median silhouette depth {depth:.1f} m; t over the "
          f"views of the loss at +-2 / 4 / 8 cm (x sideways, y vertical, z forward)", flush=True)
    print(f"    {'score':34s} " + "  ".join(f"{a}{c:<2d}" for a in "xyz" for c in OFFSETS_CM), flush=True)
    for name, score in scores.items():
        ts = [loss_t(score, T_true, axis, cm, depth) for axis in range(3) for cm in OFFSETS_CM]
        print(f"    {name:34s} " + " ".join(f"{t:+4.1f}" for t in ts), flush=True)


if __name__ == "__main__":
    main()
