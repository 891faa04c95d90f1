"""The score gate: candidates split the correction exactly; a candidate passes on a clear paired gain only."""

import numpy as np
import pytest

from pipeline.calibrate.edge_score import edge_map
from pipeline.calibrate.gate import CANDIDATES, _paired, decide, decide_held_out, refinement_candidates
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


def test_the_held_out_verdict_scores_with_the_scores_it_is_given():
    """Five distinct frames whose stand-in score rises with the offset x: folds moved 10 cm pass, unmoved ones not."""
    base, slope = np.array([0.5, 0.4, 0.6, 0.55, 0.45]), np.array([1.0, 1.2, 0.9, 1.1, 1.0])
    asked = []

    def scores(T: np.ndarray, columns, subset=None) -> np.ndarray:
        asked.append(columns)
        return base + slope * T[0, 3]

    moved = make_transform(np.eye(3), [0.1, 0.0, 0.0])
    groups = np.arange(5)
    gate = decide_held_out(scores, CAMERA.width, groups, np.eye(4), moved, [([k], moved) for k in range(5)], 0.0, 3.0)
    assert gate.choice == "refined" and set(asked) == {None}  # distinct frames: whole images
    assert gate.validation["held_out_gain"] == pytest.approx(0.104) and gate.validation["frames"] == 5
    assert gate.after == pytest.approx(base.mean() + 0.104) and gate.before == pytest.approx(base.mean())
    kept = decide_held_out(scores, CAMERA.width, groups, np.eye(4), moved, [([k], np.eye(4)) for k in range(5)], 0.0,
                           3.0)
    assert kept.choice is None and kept.validation["held_out_gain"] == 0.0


def _copies(T_true: np.ndarray, n: int = 8) -> list:
    """The same frame ``n`` times, bit for bit (a drive built from one real frame, or a parked vehicle)."""
    return _frames(T_true, 1) * n


def test_copies_of_one_view_are_one_frame_and_the_gate_tests_on_image_strips():
    off = make_transform(euler_xyz_to_matrix(0.0, np.deg2rad(2.0), 0.0), [0.04, 0.0, 0.0])
    copies = _copies(np.eye(4))
    in_sample = decide(copies, CAMERA, off, np.eye(4), min_gain=0.0, min_t=3.0)  # every copy counted: t is infinite
    assert in_sample.candidates["full"]["t"] == float("inf")
    grouped = decide(copies, CAMERA, off, np.eye(4), min_gain=0.0, min_t=3.0, groups=np.zeros(8, int))
    v = grouped.validation
    assert (v["units"], v["frames"], v["effective_frames"], v["folds"], v["held_out_units"]) == ("image strips", 8, 1,
                                                                                                  4, 2)
    # (the outer two strips hold no silhouette of the rectangle: undefined, so 2 of the 4 strips are tested)
    # each strip is tested with the choice made on the others: the truth aligns all, so it gains on what it was not
    # chosen on; but two strips are one degree of freedom, where t must reach 236 for min_score_t 3's false-pass rate
    assert v["held_out_gain"] > 0 and v["required_t"] == pytest.approx(235.8, abs=0.1) and grouped.choice is None
    wrong = decide(copies, CAMERA, off, off @ off, min_gain=0.0, min_t=3.0, groups=np.zeros(8, int))
    assert wrong.choice is None and wrong.validation["held_out_gain"] <= 0
    np.testing.assert_array_equal(wrong.T, off)


def test_a_gain_on_the_frames_it_was_chosen_on_alone_is_not_accepted():
    """One frame favours the refinement strongly, the others are left as they were: chosen on the others, the
    initial guess stays (gain 0 held out), and chosen with that frame, the gain is measured on frames that do not have
    it; the held-out gains do not pass, though the in-sample mean gain is positive."""
    T_true = np.eye(4)
    off = make_transform(np.eye(3), [0.04, 0.0, 0.0])
    good = _frames(T_true, 1)  # under `off` misaligned, under the truth aligned
    neutral = [(edges, np.zeros((0, 3), np.float32)) for edges, _ in _frames(T_true, 5)]  # no points: undefined
    frames = good + neutral
    decision = decide(frames, CAMERA, off, T_true, min_gain=0.0, min_t=0.0)
    assert decision.candidates["full"]["gain"] > 0  # in-sample, on the one frame where it is defined
    assert decision.choice is None and decision.validation["held_out_units"] == 1  # one defined frame: no t


def test_the_real_rellis_frame_copied_eight_times_no_longer_passes_a_worse_roll(realdata):
    """The drive of the issue: RELLIS-3D's example frame 8 times, the 2020 extrinsic as the initial guess, and the
    tiny chain's +0.88 deg roll as the refinement, which drops the label agreement from 0.597 to 0.499. Counted as 8
    frames its in-sample t was infinite and it passed; as one view tested on image strips it does not."""
    import cv2

    from pipeline.calibrate.gate import drive_frames, gate_drive
    from pipeline.core.camera import PinholeCamera
    from pipeline.io import rellis_files as rf

    ex = realdata / "rellis3d" / "utils" / "example"
    image = cv2.imread(str(ex / "frame000104-1581624663_149.jpg"))
    xyz = rf.read_bin(ex / "000104.bin")[:, :3]
    camera = PinholeCamera.from_intrinsics(*rf.read_camera_info_txt(ex / "camera_info.txt"), rf.RELLIS_DISTORTION,
                                           1920, 1200)
    T_2020 = invert_transform(rf.read_transforms_yaml(realdata / "rellis3d_v1.0" / "utils" / "example" /
                                                      "transforms.yaml"))
    rolled = make_transform(euler_xyz_to_matrix(np.deg2rad(0.88), 0.0, 0.0), [0.0, 0.0, 0.0]) @ T_2020
    frames = drive_frames([image] * 8, [xyz] * 8, camera)
    gate, warnings = gate_drive(frames, np.zeros(8, int), "8 frames show 1 distinct view", camera, T_2020, rolled,
                                0.0, 3.0)
    assert gate.candidates["full"]["gain"] > 0 and gate.candidates["full"]["t"] == float("inf")  # in-sample
    assert gate.choice is None and gate.validation["effective_frames"] == 1
    assert gate.validation["units"] == "image strips" and gate.validation["held_out_t"] < 3.0  # gain +0.007 held out
    assert warnings[0] == ("8 frames show 1 distinct view; the frames of a view count once, and the verdict tests on "
                           "image strips")
    assert "keeping the initial guess" in warnings[1]


def test_each_axis_is_judged_by_its_own_held_out_gain():
    """Frames whose score rises as the roll nears 1 deg and does not depend on the yaw: a refinement that turns both
    keeps the roll (its gain over the result with the roll at the guess is positive on every held-out frame) and not
    the yaw (a gain of exactly 0), nor a roll that overshoots to 3 deg (worse than the guess on every frame)."""
    from pipeline.calibrate.axis_hold import correction_of, moved
    from pipeline.calibrate.gate import decide_axes

    weights = np.linspace(1.0, 2.0, 6)  # each frame sees the roll with its own strength

    def scores(T, columns, subset=None):
        roll = correction_of(np.eye(4), T)[3]
        return -weights * (roll - np.deg2rad(1.0)) ** 2

    both = moved(np.eye(4), np.deg2rad([0, 0, 0, 1.0, 0, 0.8]) * np.r_[0, 0, 0, 1, 1, 1])
    folds = [([k], both) for k in range(5)]
    axes = np.array([False] * 3 + [True, False, True])
    verdicts = decide_axes(scores, CAMERA.width, np.arange(5), np.eye(4), folds, axes, 0.0, 3.0)
    assert set(verdicts) == {3, 5}
    # put back to the guess, the roll error is 1 deg instead of 0 on frames 0-4
    assert verdicts[3].gain == pytest.approx(weights[:5].mean() * np.deg2rad(1.0) ** 2, rel=1e-6)
    assert verdicts[3].passed and verdicts[3].t > 3.0 and verdicts[3].units == 5
    assert not verdicts[5].passed and verdicts[5].gain == pytest.approx(0.0, abs=1e-15)
    overshoot = moved(np.eye(4), np.deg2rad([0, 0, 0, 3.0, 0, 0]))
    worse = decide_axes(scores, CAMERA.width, np.arange(5), np.eye(4), [([k], overshoot) for k in range(5)], axes,
                        0.0, 3.0)
    assert not worse[3].passed and worse[3].gain < 0
    # paired: each fold's pair is scored by the score made at that fold's result, once per fold
    made_at = []

    def scores_at(T_select):
        made_at.append(T_select)
        return scores

    paired = decide_axes(scores, CAMERA.width, np.arange(5), np.eye(4), folds, axes, 0.0, 3.0, scores_at)
    assert len(made_at) == 5 and all(T is both for T in made_at)
    assert {a: (v.gain, v.t, v.passed) for a, v in paired.items()} == {a: (v.gain, v.t, v.passed)
                                                                       for a, v in verdicts.items()}


def test_image_strips_need_the_t_of_their_degrees_of_freedom():
    """One view cut in 4 strips: a held-out gain with t 4.4 over them passes min_score_t 3 over views but not over
    strips, where 3 degrees of freedom put t >= 9.2 at the same false-pass rate; an axis verdict says the same."""
    from pipeline.calibrate.gate import required_t

    assert required_t(3.0, "frames", 4) == 3.0
    assert required_t(3.0, "image strips", 4) == pytest.approx(9.219, abs=1e-3)
    gains = np.array([0.10, 0.14, 0.18, 0.06])  # mean 0.12, std 0.0516: t = 4.65 over 4 units
    base = np.linspace(0.3, 0.6, 4)

    def scores(T, columns, subset=None):
        return base + (gains if T[0, 3] else 0.0)

    moved = make_transform(np.eye(3), [0.01, 0.0, 0.0])
    folds = [([k], moved) for k in range(4)]
    views = decide_held_out(scores, CAMERA.width, np.arange(4), np.eye(4), moved, folds, 0.0, 3.0)
    assert views.choice == "refined" and views.validation["held_out_t"] == pytest.approx(4.648, abs=1e-3)
    assert views.validation["required_t"] == 3.0
