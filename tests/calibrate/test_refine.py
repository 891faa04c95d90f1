"""The refinement on the drive itself: silhouettes in both directions, the search's directions and bounds, the
search on the objective it is given, the silhouette objective's optimum on a toy scene, and the whole refinement with
its held-out verdict."""

from __future__ import annotations

from typing import get_args, get_type_hints

import numpy as np
import pytest

from pipeline.calibrate import silhouette_objective
from pipeline.calibrate.axis_hold import correction_of, moved
from pipeline.calibrate.edge_score import (
    depth_edge_points,
    edge_fall_off,
    edge_sigma_px,
    frame_scores,
    scan_top_ring,
)
from pipeline.calibrate.gate import Unit, decide_held_out, drive_frames, held_out_units, unit_scores
from pipeline.calibrate.objective import OBJECTIVES, drive_objective
from pipeline.calibrate.refine import (
    grid_start,
    newton_polish,
    pattern_search,
    refine_drive,
    search,
    search_directions,
)
from pipeline.calibrate.silhouette_objective import (
    MEMO_EXTRINSICS,
    FallOffMemo,
    FixedSilhouettes,
    SilhouetteMemo,
    SilhouetteObjective,
)
from pipeline.config import Config, RefineConfig, config_from_dict, to_plain
from pipeline.core.geometry import transform_points
from pipeline.errors import ConfigError
from stages.calibrate import specs
from tests.calibrate.test_edge_score import CAMERA, V0, V1, rectangle_image, rectangle_points


def test_tops_are_the_upper_and_lower_boundary_of_the_rectangle_and_the_scan_top_is_not_one() -> None:
    points, near = rectangle_points(6.0)
    slope = points[:, 1] / points[:, 2]
    top_ring = slope <= slope.min() + 1e-9  # the plane's highest ring (camera y points down)
    index, weight = depth_edge_points(points, CAMERA, kind="tops", gap_deg=1.0, band_deg=0.2, scan_top=top_ring)
    uv, _ = CAMERA.project(points[index])
    rows = np.floor(uv[:, 1] + 0.5)
    assert near[index].all() and np.allclose(weight, 1.0)  # only the near side, jump 2 -> 6 m clipped at 1
    ring_rows = np.floor(CAMERA.project(points[near])[0][:, 1] + 0.5)
    assert set(rows) == {ring_rows.min(), ring_rows.max()}  # its top and bottom rings
    assert V0 < ring_rows.min() and ring_rows.max() < V1
    alone, _ = rectangle_points(None)  # against the sky: only its top (nothing above), not its bottom
    index, _ = depth_edge_points(alone, CAMERA, kind="tops", gap_deg=1.0, band_deg=0.2)
    top = np.floor(CAMERA.project(alone)[0][:, 1] + 0.5).min()
    assert set(np.floor(CAMERA.project(alone[index])[0][:, 1] + 0.5)) == {top}
    index, _ = depth_edge_points(alone, CAMERA, kind="tops", gap_deg=1.0, band_deg=0.2,
                                 scan_top=np.ones(len(alone), bool))  # the scan's own top ring
    assert index.size == 0
    with pytest.raises(ValueError, match="kind must be 'sides' or 'tops'"):
        depth_edge_points(points, CAMERA, kind="diagonal")


def test_the_scan_top_ring_is_the_highest_elevation_within_the_ring_width() -> None:
    xyz = np.array([[10.0, 0.0, np.tan(np.deg2rad(e)) * 10.0] for e in (-15.0, 0.0, 14.5, 15.0)])
    assert scan_top_ring(xyz, ring_deg=1.0).tolist() == [False, False, True, True]
    assert scan_top_ring(np.zeros((0, 3))).shape == (0,)


def test_search_directions_pair_the_sideways_offsets_with_the_turn_that_keeps_the_median_point() -> None:
    steps = np.array([0.1, 0.2, 0.3, 0.01, 0.02, 0.03])
    directions = search_directions(steps, 10.0, np.ones(6, bool))
    expected = np.diag(steps)
    expected[4, 0], expected[3, 1] = -0.01, 0.02
    np.testing.assert_array_equal(directions, expected)
    point = np.array([[0.0, 0.0, 10.0]])  # a point at the median depth straight ahead does not move
    for column in (0, 1):
        moved_point = moved(np.eye(4), directions[:, column]) @ np.r_[point[0], 1.0]
        uv, _ = CAMERA.project(moved_point[None, :3])
        np.testing.assert_allclose(uv[0], [CAMERA.cx, CAMERA.cy], atol=0.02 * CAMERA.fx / 10.0)
    free = np.array([True, True, True, False, True, True])  # roll held: y moves alone
    assert search_directions(steps, 10.0, free)[3].tolist() == [0.0] * 6
    assert not search_directions(steps, 10.0, free)[:, 3].any()


def test_pattern_search_finds_a_quadratic_optimum_within_its_last_step_and_keeps_the_bounds() -> None:
    target = np.array([0.05, -0.03, 0.0, 0.01, 0.0, -0.02])

    def f(T: np.ndarray) -> float:
        return -float(np.sum((correction_of(np.eye(4), T) - target) ** 2))

    steps = np.full(6, 0.016)
    free = np.ones(6, bool)
    delta, best, evaluations = pattern_search(f, np.eye(4), np.zeros(6), np.diag(steps), np.full(6, 1.0), 4, 10_000)
    assert np.all(np.abs(delta - target) <= 0.001 + 1e-9) and evaluations > 12
    bounded, _, _ = pattern_search(f, np.eye(4), np.zeros(6), np.diag(steps) * free, np.full(6, 0.02), 4, 10_000)
    assert np.all(np.abs(bounded) <= 0.02 + 1e-12) and bounded[0] == pytest.approx(0.02, abs=1e-3)
    _, _, capped = pattern_search(f, np.eye(4), np.zeros(6), np.diag(steps), np.full(6, 1.0), 4, 7)
    assert capped == 7


def test_newton_polish_lands_on_a_quadratic_optimum_in_one_step_and_keeps_held_axes_and_bounds() -> None:
    target = np.array([0.05, -0.03, 0.01, 0.01, 0.0, -0.02])
    A = np.diag([1.0, 2.0, 0.5, 30.0, 20.0, 10.0])
    A[0, 4] = A[4, 0] = 2.0  # a sideways offset coupled with a turn about the vertical axis

    def f(T: np.ndarray) -> float:
        e = correction_of(np.eye(4), T) - target
        return -float(e @ A @ e)

    steps = np.full(6, 0.01)
    free = np.ones(6, bool)
    delta, best, evaluations = newton_polish(f, np.eye(4), np.zeros(6), steps, free, np.full(6, 1.0), 1)
    np.testing.assert_allclose(delta, target, atol=1e-6)  # central differences are exact on a quadratic
    assert best == pytest.approx(0.0, abs=1e-10) and evaluations == 1 + 73 + 1
    held = free.copy()
    held[2] = False
    delta, _, evaluations = newton_polish(f, np.eye(4), np.zeros(6), steps, held, np.full(6, 1.0), 1)
    assert delta[2] == 0.0 and evaluations == 1 + (1 + 2 * 5 + 4 * 10) + 1  # only the free axes are differenced
    bounded, _, _ = newton_polish(f, np.eye(4), np.zeros(6), steps, free, np.full(6, 0.02), 3)
    assert np.all(np.abs(bounded) <= 0.02 + 1e-12)


# LiDAR frame x forward, y left, z up (REP 103) into the camera optical frame
LIDAR_TO_CAMERA = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def _toy_drive():
    """The rectangle scene of the edge-score tests as one frame, its cloud in a LiDAR frame (truth LIDAR_TO_CAMERA)."""
    points, _ = rectangle_points(6.0)
    return [rectangle_image()], [points @ LIDAR_TO_CAMERA[:3, :3]]


class _Quadratic:
    """A stand-in objective: ``-|correction_of(T_0, T) - target|^2`` whatever it is fixed at, recording each fixing."""

    median_depth = 10.0

    def __init__(self, T_0: np.ndarray, target: np.ndarray):
        self.camera, self.T_0, self.target, self.fixings = CAMERA, T_0, target, []

    def fixed(self, units, T_select, sigma_px, smooth=False):
        self.fixings.append((len(units), sigma_px, smooth))
        return self

    def __len__(self) -> int:
        return 1

    def entry_scores(self, T: np.ndarray) -> np.ndarray:
        return np.array([-float(np.sum((correction_of(self.T_0, T) - self.target) ** 2))])

    def __call__(self, T: np.ndarray) -> float:
        return float(self.entry_scores(T).mean())

    def many(self, Ts: np.ndarray) -> np.ndarray:
        return np.array([self(T) for T in Ts])

    def frame_scores(self, T, columns=None):
        return self.entry_scores(T)


def test_the_search_climbs_the_objective_it_is_given() -> None:
    T_0 = moved(LIDAR_TO_CAMERA, np.array([0.1, 0.0, 0.0, 0.02, 0.0, 0.0]))
    target = np.array([0.0, 0.0, 0.0, 0.012, -0.02, 0.007])  # turns (radians) well inside the 3 deg bounds
    objective = _Quadratic(T_0, target)
    result = search(objective, [Unit((0,)), Unit((1,))], T_0, np.ones(6, bool), RefineConfig(levels=(4.0, 2.0, 1.0)))
    assert objective.fixings == [(2, 12.0, False), (2, 6.0, False), (2, 3.0, False)]  # a level per fall-off
    last_step = 3.0 / CAMERA.fx / 4  # the finest level's fall-off angle, halved twice
    np.testing.assert_allclose(correction_of(T_0, result.T), target, atol=last_step)
    assert result.levels[-1].after == pytest.approx(objective(result.T)) and result.levels[-1].after > -1e-5


def test_the_silhouette_objective_is_highest_at_the_truth_and_a_turned_start_is_searched_back() -> None:
    images, clouds = _toy_drive()
    units = [Unit((0,))]
    turned = moved(LIDAR_TO_CAMERA, np.array([0.0, 0.0, 0.0, 0.0, np.deg2rad(2.0), 0.0]))  # 10 px sideways
    silhouettes = SilhouetteObjective(images, clouds, CAMERA, RefineConfig(silhouettes="both"))
    objective = silhouettes.fixed(units, LIDAR_TO_CAMERA, 3.0)
    assert objective(LIDAR_TO_CAMERA) > 0.75  # silhouettes within a pixel of an edge
    assert objective(turned) < objective(LIDAR_TO_CAMERA) - 0.2  # the sides leave their edges (the tops stay)
    settings = RefineConfig(levels=(4.0, 2.0, 1.0), offset_levels=0)
    free = np.array([False] * 3 + [True] * 3)
    result = search(silhouettes, units, turned, free, settings)
    assert np.abs(np.rad2deg(correction_of(LIDAR_TO_CAMERA, result.T)[3:])).max() < 0.15
    assert all(level.after >= level.before for level in result.levels) and result.evaluations > 0
    assert np.allclose(correction_of(LIDAR_TO_CAMERA, result.T)[:3], 0.0)  # offsets not searched at offset_levels 0


def test_refine_drive_and_its_held_out_verdict_on_image_strips_of_one_view() -> None:
    images, clouds = _toy_drive()
    turned = moved(LIDAR_TO_CAMERA, np.array([0.0, 0.0, 0.0, np.deg2rad(-1.0), np.deg2rad(1.5), 0.0]))
    groups = np.zeros(1, np.int64)
    kind, units = held_out_units(groups, CAMERA.width)
    assert kind == "image strips" and [u.columns for u in units] == [(-np.inf, 80.0), (80.0, 160.0), (160.0, 240.0),
                                                                     (240.0, np.inf)]
    objective = drive_objective(images, clouds, CAMERA, RefineConfig(offset_levels=0))
    refinement = refine_drive(objective, units, turned, None, RefineConfig(offset_levels=0), max_std_cm=100.0,
                              max_std_deg=5.0)
    assert refinement.start == "initial" and len(refinement.folds) == 4
    assert np.abs(np.rad2deg(correction_of(LIDAR_TO_CAMERA, refinement.T)[3:5])).max() < 0.4  # 2 px at f = 300 px
    assert refinement.evaluations == (refinement.at_optimum.evaluations + refinement.full.evaluations
                                      + sum(f.search.evaluations for f in refinement.folds)
                                      + (0 if refinement.at_result is refinement.at_optimum
                                         else refinement.at_result.evaluations))
    gate = decide_held_out(objective.frame_scores, CAMERA.width, groups, turned, refinement.T,
                           [(f.test, f.T) for f in refinement.folds], 0.0, 0.0)
    assert gate.validation["units"] == "image strips" and gate.validation["folds"] == 4
    assert gate.validation["held_out_gain"] > 0.1 and gate.choice == "refined" and gate.after > gate.before


def test_the_silhouettes_verdict_is_the_score_gates_own() -> None:
    images, clouds = _toy_drive()
    objective = SilhouetteObjective(images, clouds, CAMERA, RefineConfig(silhouettes="tops"))
    gate_frames = drive_frames(images, clouds, CAMERA)
    turned = moved(LIDAR_TO_CAMERA, np.array([0.0, 0.0, 0.0, 0.0, np.deg2rad(1.0), 0.0]))
    for T in (LIDAR_TO_CAMERA, turned):
        for columns in (None, (80.0, 160.0)):
            np.testing.assert_array_equal(objective.frame_scores(T, columns), frame_scores(gate_frames, CAMERA, T,
                                                                                           columns))


def _near_left_border(cloud: np.ndarray) -> np.ndarray:
    """The truth turned so that the toy rectangle's left side lies 5 px from the image's left border."""
    index, _ = depth_edge_points(transform_points(LIDAR_TO_CAMERA, cloud), CAMERA, kind="sides")
    u_left = CAMERA.project(transform_points(LIDAR_TO_CAMERA, cloud[index]))[0][:, 0].min()
    return moved(LIDAR_TO_CAMERA, np.array([0.0, 0.0, 0.0, 0.0, -np.arctan((u_left - 5.0) / CAMERA.fx), 0.0]))


def test_the_paired_score_scores_the_silhouettes_found_at_its_reference_away_from_the_border() -> None:
    images, clouds = _toy_drive()
    objective = SilhouetteObjective(images, clouds, CAMERA, RefineConfig(silhouettes="both"))
    sigma = edge_sigma_px(CAMERA)
    paired = objective.scores_at(LIDAR_TO_CAMERA)
    lowered = moved(LIDAR_TO_CAMERA, np.array([0.0, 0.1, 0.0, 0.0, 0.0, 0.0]))  # 5 px down at 6 m, f = 300 px
    for T in (LIDAR_TO_CAMERA, lowered):  # the points found at the reference, scored under T
        fixed = FixedSilhouettes(objective.frames, CAMERA, [Unit((0,))], LIDAR_TO_CAMERA, sigma, objective.kinds,
                                 "exponential", 4.0 * sigma)
        assert paired(T, None)[0] == pytest.approx(fixed(T), abs=1e-12)
    assert paired(LIDAR_TO_CAMERA, None)[0] > paired(lowered, None)[0] + 0.2  # the tops leave their edges
    turned = _near_left_border(clouds[0])  # its points there are left out
    near_border = (-np.inf, 4.0 * sigma)
    everything = FixedSilhouettes(objective.frames, CAMERA, [Unit((0,), near_border)], turned, sigma,
                                  objective.kinds, "exponential")
    assert len(everything) == 1 and np.isnan(objective.scores_at(turned)(turned, near_border)[0])


def test_the_border_margin_keeps_only_the_silhouettes_that_far_inside_the_image_at_each_level() -> None:
    images, clouds = _toy_drive()
    turned = _near_left_border(clouds[0])
    counts = {}
    for margin in (0.0, 2.0):
        objective = SilhouetteObjective(images, clouds, CAMERA, RefineConfig(border_margin=margin))
        fixed = objective.fixed([Unit((0,))], turned, 3.0)
        counts[margin] = sum(len(entry[1]) for entry in fixed.entries)
        uv, _ = CAMERA.project(transform_points(turned, np.concatenate([entry[1] for entry in fixed.entries])))
        assert uv[:, 0].min() >= margin * 3.0 and uv[:, 0].max() <= CAMERA.width - 1 - margin * 3.0
    assert 0 < counts[2.0] < counts[0.0]  # the points of the left side, 5 px from the border, are left out at 6 px


def test_axes_held_by_an_earlier_round_are_not_searched_and_keep_their_reason() -> None:
    images, clouds = _toy_drive()
    start = moved(LIDAR_TO_CAMERA, np.array([0.0, 0.0, 0.0, 0.0, np.deg2rad(1.5), 0.0]))
    settings = RefineConfig(offset_levels=1, levels=(2.0, 1.0))
    objective = drive_objective(images, clouds, CAMERA, settings)
    units = held_out_units(np.zeros(1, np.int64), CAMERA.width)[1]
    refinement = refine_drive(objective, units, start, None, settings, max_std_cm=100.0, max_std_deg=5.0,
                              held={"x": "an earlier round", "roll": "an earlier round"})
    # held: what is left is the later search's turn applied to the earlier one's correction (< 1 mm, < 0.01 deg)
    correction = correction_of(start, refinement.T)
    assert correction[0] == pytest.approx(0.0, abs=1e-3) and correction[3] == pytest.approx(0.0, abs=1e-4)
    assert not refinement.observed[0] and not refinement.observed[3]
    assert refinement.held["x"] == refinement.held["roll"] == "an earlier round"
    assert abs(np.rad2deg(correction[4]) + 1.5) < 0.4 and all(
        abs(correction_of(start, fold.T)[0]) < 1e-3 for fold in refinement.folds)


def test_frame_scores_of_a_subset_score_only_those_frames_and_the_same_as_all() -> None:
    images, clouds = _toy_drive()
    frames = drive_frames(images * 3, clouds * 3, CAMERA)
    all_frames = frame_scores(frames, CAMERA, LIDAR_TO_CAMERA, (80.0, 160.0))
    some = frame_scores(frames, CAMERA, LIDAR_TO_CAMERA, (80.0, 160.0), subset=[2, 0])
    assert np.isfinite(all_frames).all() and np.isnan(some[1])
    np.testing.assert_array_equal(some[[0, 2]], all_frames[[0, 2]])
    units = [Unit((0,), (80.0, 160.0)), Unit((2,), (80.0, 160.0))]
    calls = []

    def scores(T, columns, subset=None):
        calls.append(subset)
        return frame_scores(frames, CAMERA, T, columns, subset)

    np.testing.assert_array_equal(unit_scores(scores, LIDAR_TO_CAMERA, units), all_frames[[0, 2]])
    assert calls == [[0, 2]]  # one call for the units of one strip, only their frames


def test_the_memo_finds_each_frames_silhouettes_once_per_extrinsic_and_forgets_the_oldest() -> None:
    images, clouds = _toy_drive()
    objective = SilhouetteObjective(images * 2, clouds * 2, CAMERA, RefineConfig(silhouettes="both"))
    memo = SilhouetteMemo(objective.frames, CAMERA, objective.kinds)
    strips = [Unit((0,), (0.0, 160.0)), Unit((0,), (160.0, np.inf)), Unit((1,))]
    remembered = FixedSilhouettes(objective.frames, CAMERA, strips, LIDAR_TO_CAMERA, 3.0, objective.kinds,
                                  "exponential", found=memo)
    alone = FixedSilhouettes(objective.frames, CAMERA, strips, LIDAR_TO_CAMERA, 3.0, objective.kinds, "exponential")
    assert len(remembered.entries) == len(alone.entries) == 3
    for (i, xyz, weights), (j, xyz_alone, weights_alone) in zip(remembered.entries, alone.entries):
        assert i == j
        np.testing.assert_array_equal(xyz, xyz_alone)
        np.testing.assert_array_equal(weights, weights_alone)
    assert memo(0, LIDAR_TO_CAMERA) is memo(0, LIDAR_TO_CAMERA.copy())  # one finding for both strips of frame 0
    first = memo(0, LIDAR_TO_CAMERA)
    for k in range(MEMO_EXTRINSICS):
        memo(0, moved(LIDAR_TO_CAMERA, np.array([0.0, 0.0, 0.0, 0.0, 1e-3 * (k + 1), 0.0])))
    again = memo(0, LIDAR_TO_CAMERA)
    assert again is not first  # forgotten after MEMO_EXTRINSICS others, found again the same
    np.testing.assert_array_equal(again[0], first[0])


def test_many_scores_each_extrinsic_as_a_call_on_it_does_also_in_batches(monkeypatch) -> None:
    images, clouds = _toy_drive()
    objective = SilhouetteObjective(images, clouds, CAMERA, RefineConfig(silhouettes="both"))
    fixed = objective.fixed([Unit((0,), (0.0, 160.0)), Unit((0,), (160.0, np.inf))], LIDAR_TO_CAMERA, 3.0)
    turns = np.deg2rad(np.linspace(-3.0, 3.0, 13))
    Ts = np.stack([moved(LIDAR_TO_CAMERA, np.array([0.0, 0.0, 0.0, 0.0, a, 0.0])) for a in turns])
    one_by_one = [fixed(T) for T in Ts]
    np.testing.assert_array_equal(fixed.many(Ts), one_by_one)
    monkeypatch.setattr(silhouette_objective, "BATCH_POINTS", 1)  # one extrinsic per batch
    np.testing.assert_array_equal(fixed.many(Ts), one_by_one)
    assert np.argmax(one_by_one) == 6 and len(set(one_by_one)) > 3  # best at the truth's turn, and not flat


def test_the_grid_takes_the_first_of_equal_best_turns_and_never_a_nan() -> None:
    bounds = np.array([0.0] * 3 + [0.2] * 3)
    axes = np.array([False] * 4 + [True, False])
    delta0 = np.array([0.0, 0.0, 0.0, 0.0, 0.05, 0.0])
    seen = []

    def scores(values):
        def f_many(Ts):
            seen.append([correction_of(np.eye(4), T)[4] for T in Ts])
            return np.array(values)
        return f_many

    best, evaluations = grid_start(scores([np.nan, 0.7, 0.5, 0.7, np.nan]), np.eye(4), delta0, 0.1, axes, bounds)
    np.testing.assert_allclose(seen[0], [-0.15, -0.05, 0.05, 0.15, 0.25], atol=1e-12)  # delta0 a grid point
    assert evaluations == 5 and best[4] == pytest.approx(-0.05) and best[[0, 1, 2, 3, 5]].tolist() == [0.0] * 5
    best, _ = grid_start(scores([np.nan] * 5), np.eye(4), delta0, 0.1, axes, bounds)
    np.testing.assert_array_equal(best, delta0)


def test_the_fall_off_memo_keeps_the_maps_last_asked_for_within_its_budget() -> None:
    images, clouds = _toy_drive()
    frames = SilhouetteObjective(images * 3, clouds * 3, CAMERA, RefineConfig()).frames
    one_map = CAMERA.width * CAMERA.height * 4
    memo = FallOffMemo(frames, budget_bytes=2 * one_map)
    first = memo(0, 3.0, "exponential")
    np.testing.assert_array_equal(first, edge_fall_off(frames[0].distance, 3.0, "exponential"))
    assert memo(0, 3.0, "exponential") is first and not first.flags.writeable
    gaussian = memo(0, 3.0, "gaussian")
    np.testing.assert_array_equal(gaussian, edge_fall_off(frames[0].distance, 3.0, "gaussian"))
    memo(1, 3.0, "exponential")  # a third map: the oldest (frame 0, exponential) goes
    assert memo(0, 3.0, "gaussian") is gaussian and memo(0, 3.0, "exponential") is not first
    nothing = FallOffMemo(frames, budget_bytes=0)
    assert nothing(2, 6.0, "exponential") is not nothing(2, 6.0, "exponential")


def test_every_configurable_objective_is_registered_and_an_unknown_one_is_a_config_error() -> None:
    assert set(OBJECTIVES) == set(get_args(get_type_hints(RefineConfig)["objective"]))
    with pytest.raises(ConfigError) as error:
        config_from_dict({"calibrate": {"refine": {"objective": "mutual_information"}}})
    assert str(error.value) == 'calibrate.refine.objective: expected one of "silhouette", got "mutual_information"'


def test_the_options_added_later_are_not_in_the_calibrate_stages_cache_key_at_their_defaults() -> None:
    later = {"objective", "axis_verdict", "rounds", "newton_steps", "border_margin"}
    refine = specs(Config())[0].config["calibrate"]["refine"]
    assert not later & set(refine)
    assert refine == {k: v for k, v in to_plain(RefineConfig()).items() if k not in later}
    changed = specs(config_from_dict({"calibrate": {"refine": {"rounds": 3, "axis_verdict": "paired"}}}))[0]
    assert changed.config["calibrate"]["refine"]["rounds"] == 3
    assert changed.config["calibrate"]["refine"]["axis_verdict"] == "paired"


def test_refine_levels_must_be_positive() -> None:
    with pytest.raises(ConfigError, match=r"calibrate.refine.levels: expected positive fall-off multiples, got \[2.0, "
                                          r"-1.0\]"):
        config_from_dict({"calibrate": {"refine": {"levels": [2, -1]}}})
    with pytest.raises(ConfigError, match="calibrate.refine.silhouettes"):
        config_from_dict({"calibrate": {"refine": {"silhouettes": "diagonal"}}})


def test_the_result_std_is_the_larger_of_curvature_and_the_folds_jackknife() -> None:
    from pipeline.calibrate.observability import Observability
    from pipeline.calibrate.refine import Fold, Refinement, Search

    offsets = [0.01, 0.03, 0.02, 0.02]  # x of four folds: jackknife sqrt(3/4 * 0.0002) = 0.01225
    folds = [Fold([k], Search(moved(np.eye(4), np.array([x, 0, 0, 0, 0, 0.001 * k])), [])) for k, x in
             enumerate(offsets)]
    curvature = Observability(np.array([0.001, 0.5, 0.5, 0.01, 0.01, 0.0001]), np.zeros((6, 6)), 0.01, 73)
    observed = np.array([True, False, True, True, True, True])
    refinement = Refinement(np.eye(4), np.eye(4), "initial", observed, curvature, curvature, Search(np.eye(4), []),
                            folds, 1.0, {"y": "not constrained"}, observed)
    spread = refinement.fold_spread()
    assert spread[0] == pytest.approx(np.sqrt(0.75 * 0.0002), rel=1e-6) and spread[1] == pytest.approx(0.0, abs=1e-12)
    assert spread[5] == pytest.approx(np.sqrt(0.75 * 5e-6), rel=1e-4)  # yaw 0, 1, 2, 3 mrad
    std = refinement.std()
    assert std[0] == pytest.approx(spread[0]) and np.isnan(std[1]) and std[2] == 0.5 and std[3] == 0.01
    assert std[5] == pytest.approx(spread[5])


def test_the_turns_uncertainty_includes_what_the_held_offsets_do_to_them():
    """A score whose yaw optimum moves with the sideways offset (curvature -b on yaw, -c between x and yaw): an x
    held e off the truth moves the best yaw by c e / b, so its std gains c / b times the assumed offset error; roll
    and pitch, uncoupled, gain nothing; with no error assumed the std is the curvature's alone."""
    from pipeline.calibrate.observability import Observability
    from pipeline.calibrate.refine import Refinement, Search

    b, c = 4.0, 0.5
    H = -np.eye(6)
    H[5, 5], H[0, 5], H[5, 0] = -b, -c, -c
    std = np.array([0.01, 0.01, 0.01, 0.002, 0.002, 0.002])
    seen = Observability(std, H, 1e-3, 73)
    observed = np.array([False] * 3 + [True] * 3)

    def refinement(held_offset_std_m: float) -> Refinement:
        return Refinement(np.eye(4), np.eye(4), "initial", observed, seen, seen, Search(np.eye(4), []), [], 0.0, {},
                          np.ones(6, bool), held_offset_std_m)

    shift = refinement(0.05).held_offset_shift()
    np.testing.assert_allclose(shift, [0, 0, 0, 0, 0, 0.05 * c / b], atol=1e-15)
    np.testing.assert_allclose(refinement(0.05).std()[3:], [0.002, 0.002, np.hypot(0.002, 0.05 * c / b)])
    assert np.isnan(refinement(0.05).std()[:3]).all()
    np.testing.assert_allclose(refinement(0.0).std()[3:], std[3:])
