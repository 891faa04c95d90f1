"""The procedural scene: near objects stand in the band they promise; without them the scene is today's."""

from __future__ import annotations

from collections import Counter

import numpy as np

from pipeline.synth.scene import NEAR_KINDS, Scene, SceneParams, generate_scene

SMALL = SceneParams(path_length_m=60.0, path_margin_m=20.0)


def _distance_to_path(scene: Scene, xy: np.ndarray) -> np.ndarray:
    """Euclidean distance of world points ``(n, 2)`` from the path, sampled every 5 mm over the stations objects use
    (and 10 m beyond): exact to a few micrometres at the distances checked."""
    p = scene.params
    stations = np.arange(-p.path_margin_m - 10.0, p.path_length_m + p.path_margin_m + 10.0, 0.005)
    curve = scene.path.point(stations)
    return np.array([np.min(np.hypot(*(curve - q).T)) for q in xy])


def test_near_objects_reach_to_within_their_band_of_the_road_edge() -> None:
    params = SceneParams(**{**SMALL.__dict__, "n_near": 60.0})
    without = generate_scene(np.random.default_rng(5), SMALL)
    scene = generate_scene(np.random.default_rng(5), params)
    first = len(without.objects)  # the near objects are placed last: the scene before them is the one without
    assert len(without.primitives) < len(scene.primitives)
    for name in ("center", "size", "yaw", "kind", "albedo", "tex_seed"):
        np.testing.assert_array_equal(getattr(scene.primitives, name)[: len(without.primitives)],
                                      getattr(without.primitives, name))
    near = scene.objects[first:]
    assert len(near) > 40 and {o.kind for o in near} == set(NEAR_KINDS)
    P = scene.primitives
    base = np.array([o.primitives.start for o in near])  # trunk, bush or rock ellipsoid, pole: centred on position
    np.testing.assert_array_equal(P.center[base, :2], np.array([o.position[:2] for o in near]))
    reach = np.array([o.road_clearance for o in near])
    edge = _distance_to_path(scene, P.center[base, :2]) - reach - params.road_half_width_m
    assert edge.min() >= -1e-4 and edge.max() <= params.near_band_m + 1e-4, (edge.min(), edge.max())
    assert edge.max() - edge.min() > 0.8 * params.near_band_m  # spread over the band, not at one distance
    round_ = [i for i, o in enumerate(near) if o.kind in ("bush", "rock")]  # one ellipsoid: its reach is its semi-axis
    np.testing.assert_array_equal(reach[round_], P.size[base[round_], 0])
    # the low parts stay off the road: nothing of a near object's base primitive is within the road band
    assert np.all(_distance_to_path(scene, P.center[base, :2]) - P.size[base, 0] >= params.road_half_width_m - 1e-4)


def test_without_near_objects_the_scene_is_todays() -> None:
    """Figures of this seed's scene before near objects existed (integers, and sums rounded well above float noise),
    and the generator's next draw: the option draws no random number when off, so the rig and schedule drawn after
    the scene are unchanged too."""
    rng = np.random.default_rng(5)
    scene = generate_scene(rng, SMALL)
    P = scene.primitives
    assert len(scene.objects) == 147 and len(P) == 255
    assert sorted(Counter(o.kind for o in scene.objects).items()) == [
        ("box", 17), ("bush", 39), ("person", 8), ("pole", 16), ("rock", 15), ("tree", 47), ("wall", 5)]
    np.testing.assert_allclose(P.center.sum(0), [4458.342474, -1040.328957, 1063.225726], atol=1e-4)
    np.testing.assert_allclose(P.size.sum(0), [238.90894, 192.651858, 442.019729], atol=1e-4)
    assert int(P.tex_seed.astype(np.int64).sum()) == 140972352
    assert rng.integers(0, 2**31) == 528190247
