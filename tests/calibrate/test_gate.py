"""The score gate: candidates split the correction exactly; a candidate passes on a clear paired gain only."""

import numpy as np

from pipeline.calibrate.edge_score import edge_map
from pipeline.calibrate.gate import CANDIDATES, _paired, decide, refinement_candidates
from pipeline.core.geometry import euler_xyz_to_matrix, invert_transform, make_transform
from tests.calibrate.test_edge_score import CAMERA, rectangle_image, rectangle_points


def test_candidates_split_the_correction_in_the_camera_frame():
    T_initial = make_transform(euler_xyz_to_matrix(-1.5, 0.1, -1.6), [0.2, -0.1, 0.4])
    R = make_transform(euler_xyz_to_matrix(0.02, -0.01, 0.03), [0, 0, 0])
    t = make_transform(np.eye(3), [0.05, -0.02, 0.1])
    c = refinement_candidates(T_initial, t @ R @ T_initial)
    np.testing.assert_allclose(c["rotation_only"], R @ T_initial, atol=1e-12)
    np.testing.assert_allclose(c["translation_only"], t @ T_initial, atol=1e-12)
    np.testing.assert_allclose(c["full"], t @ R @ T_initial, atol=0)
    np.testing.assert_array_equal(c["initial"], T_initial)
    # a step of fraction s: the same rotation axis at s times the angle (two half turns make the whole), s times the
    # offset
    half = c["step_0.5"] @ invert_transform(T_initial)
    np.testing.assert_allclose(half[:3, :3] @ half[:3, :3], (t @ R)[:3, :3], atol=1e-12)
    np.testing.assert_allclose(half[:3, 3], 0.5 * (t @ R)[:3, 3], atol=1e-15)
    quarter = c["step_0.25"] @ invert_transform(T_initial)
    np.testing.assert_allclose(np.linalg.matrix_power(quarter[:3, :3], 4), (t @ R)[:3, :3], atol=1e-12)
    assert list(c) == ["initial", *CANDIDATES]


def test_paired_statistics_exact():
    initial = np.array([0.5, 0.4, np.nan, 0.6])
    candidate = np.array([0.6, 0.6, 0.9, 0.6])
    s = _paired(candidate, initial)
    d = np.array([0.1, 0.2, 0.0])
    assert s["frames"] == 3 and np.isclose(s["gain"], d.mean())
    assert np.isclose(s["t"], d.mean() / (d.std(ddof=1) / np.sqrt(3)))
    assert np.isclose(s["improved_fraction"], 2 / 3) and np.isclose(s["score"], 0.675)
    assert np.isnan(_paired(np.array([0.7]), np.array([0.5]))["t"])  # one frame cannot give a t-statistic


def _frames(T_true: np.ndarray, n: int = 4) -> list:
    """The exact rectangle scene seen ``n`` times (LiDAR frame = camera frame moved by ``inv(T_true)``), with a
    little per-frame noise on the points so that paired gains have a spread."""
    rng = np.random.default_rng(0)
    points, _ = rectangle_points(z_far=8.0)
    edges = edge_map(rectangle_image())
    lidar = invert_transform(T_true)
    frames = []
    for _ in range(n):
        noisy = points + rng.normal(0, 0.002, points.shape)
        frames.append((edges, (noisy @ lidar[:3, :3].T + lidar[:3, 3]).astype(np.float32)))
    return frames


def test_a_refinement_onto_the_truth_passes_and_a_wrong_one_keeps_the_initial_guess():
    T_true = np.eye(4)
    off = make_transform(euler_xyz_to_matrix(0.0, np.deg2rad(2.0), 0.0), [0.04, 0.0, 0.0])
    frames = _frames(T_true)
    good = decide(frames, CAMERA, off @ T_true, T_true, min_gain=0.0, min_t=3.0)
    assert good.choice == "full" and good.after > good.before
    np.testing.assert_array_equal(good.T, T_true)
    worse = off @ off @ T_true  # twice as far off: neither half of this "correction" helps
    bad = decide(frames, CAMERA, off @ T_true, worse, min_gain=0.0, min_t=3.0)
    assert bad.choice is None and bad.after == bad.before
    np.testing.assert_array_equal(bad.T, off @ T_true)


def test_the_good_half_of_a_refinement_is_kept():
    """The refinement fixes the rotation and ruins the translation: only its rotation passes."""
    T_initial = make_transform(euler_xyz_to_matrix(0.0, np.deg2rad(2.0), 0.0), [0.0, 0.0, 0.0])
    T_refined = make_transform(np.eye(3), [0.15, 0.0, 0.0])  # rotation right, 15 cm sideways wrong
    decision = decide(_frames(np.eye(4)), CAMERA, T_initial, T_refined, min_gain=0.0, min_t=3.0)
    assert decision.choice == "rotation_only"
    np.testing.assert_allclose(decision.T, np.eye(4), atol=1e-12)


def test_a_tiny_gain_needs_the_threshold():
    T_initial = make_transform(np.eye(3), [0.004, 0.0, 0.0])
    frames = _frames(np.eye(4))
    assert decide(frames, CAMERA, T_initial, np.eye(4), min_gain=0.5, min_t=0.0).choice is None


def test_an_overshooting_refinement_keeps_the_part_of_the_way_that_scores_best():
    """The initial guess is 2 degrees off in pitch; the "refinement" turns 4 degrees: half of it lands on the truth."""
    T_initial = make_transform(euler_xyz_to_matrix(0.0, np.deg2rad(2.0), 0.0), [0.0, 0.0, 0.0])
    T_refined = make_transform(euler_xyz_to_matrix(0.0, np.deg2rad(-2.0), 0.0), [0.0, 0.0, 0.0])
    decision = decide(_frames(np.eye(4)), CAMERA, T_initial, T_refined, min_gain=0.0, min_t=3.0)
    assert decision.choice == "step_0.5"
    np.testing.assert_allclose(decision.T, np.eye(4), atol=1e-12)
