"""Precompute: subsampling, culling, the fixed evaluation perturbations (and LCCNet's CSV), the stage end to end."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import zarr

from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import invert_transform, sample_perturbation, transform_points
from pipeline.data import precompute as pc
from pipeline.errors import InputError

CAMERA = PinholeCamera.from_intrinsics(
    562.7, 561.7, 191.9, 124.9, (-0.134313, -0.025905, 0.002181, 0.00084, 0.0), 384, 240
)


def test_point_subsampling_keeps_every_kth_point() -> None:
    points = np.zeros((1001, 4), np.float32)
    ring = np.zeros(1001, np.int16)
    for rate, expected in ((1, 1001), (2, 501), (4, 251), (8, 126)):
        kept = pc.subsample(points, ring, rate, "point")
        assert len(kept) == expected
        assert np.all(np.diff(kept) == rate)


def test_ring_subsampling_keeps_every_kth_beam_and_needs_rings() -> None:
    ring = np.tile(np.arange(32, dtype=np.int16), 100)
    points = np.zeros((len(ring), 4), np.float32)
    kept = pc.subsample(points, ring, 4, "ring")
    assert len(kept) == 800 and set(ring[kept]) == set(range(0, 32, 4))
    with pytest.raises(InputError, match="subsample_mode: ring needs each point's beam"):
        pc.subsample(points, np.full(len(ring), -1, np.int16), 2, "ring")


def test_cull_keeps_what_a_perturbation_could_bring_into_view() -> None:
    half_fov = pc.half_fov_rad(CAMERA)
    assert np.deg2rad(20) < half_fov < np.deg2rad(30)  # RELLIS-3D: 37.7 deg horizontal, wider on the diagonal
    rot, trans, margin = np.deg2rad(5.0), 0.5, 5.0
    cone = half_fov + np.sqrt(3) * rot + np.deg2rad(margin)

    def at_angle(angle: float, distance: float) -> np.ndarray:
        return distance * np.array([np.sin(angle), 0.0, np.cos(angle)])

    points = np.stack([
        at_angle(0.0, 20.0),            # straight ahead: kept
        at_angle(cone - 0.01, 20.0),    # just inside the cone: kept
        at_angle(cone + 0.01, 20.0),    # just outside: dropped
        at_angle(np.pi, 20.0),          # behind: dropped
        at_angle(np.pi, 1.0),           # behind but within 2*sqrt(3)*0.5 m: kept
        np.zeros(3),                    # the origin: dropped
    ]).astype(np.float32)
    assert list(pc.cull_mask(points, CAMERA, rot, trans, margin)) == [True, True, False, False, True, False]


def test_fixed_perturbations_are_seeded_within_range_and_match_their_matrices() -> None:
    table = pc.fixed_perturbations(50, 0.5, 5.0, (1, 2, 0))
    assert table.shape == (50, 6)
    np.testing.assert_array_equal(table, pc.fixed_perturbations(50, 0.5, 5.0, (1, 2, 0)))
    assert not np.array_equal(table, pc.fixed_perturbations(50, 0.5, 5.0, (1, 2, 1)))
    assert np.abs(table[:, :3]).max() <= 0.5 and np.abs(table[:, 3:]).max() <= np.deg2rad(5.0)
    H, params = sample_perturbation(np.random.default_rng(7), 0.1, 0.2)
    np.testing.assert_allclose(pc.perturbation_matrix(params), H, atol=1e-15)


def test_lccnet_csv_has_its_header_and_the_sampled_h(tmp_path: Path) -> None:
    table = pc.fixed_perturbations(3, 1.5, 20.0, (0, 0, 0))
    pc.write_lccnet_csv(tmp_path / "val.csv", np.array([4, 9, 11]), table)
    rows = list(csv.reader(open(tmp_path / "val.csv")))
    assert rows[0] == ["id", "tx", "ty", "tz", "rx", "ry", "rz"]
    assert [int(r[0]) for r in rows[1:]] == [4, 9, 11]
    np.testing.assert_allclose(np.array(rows[1:], dtype=float)[:, 1:], table, atol=1e-9)


def test_perturbed_depth_undone_by_the_inverse_is_the_true_depth(rng: np.random.Generator) -> None:
    cloud = np.column_stack([rng.uniform(-8, 8, 3000), rng.uniform(-3, 3, 3000), rng.uniform(2, 40, 3000)]).astype(
        np.float32
    )
    H, _ = sample_perturbation(rng, np.deg2rad(5), 0.5)
    truth = pc.perturbed_depth(cloud, np.eye(4), CAMERA, (96, 160), "maxpool", 80.0)
    moved = transform_points(H, cloud.astype(np.float64)).astype(np.float32)
    perturbed = pc.perturbed_depth(moved, np.eye(4), CAMERA, (96, 160), "maxpool", 80.0)
    assert not np.allclose(perturbed, truth)
    restored = pc.perturbed_depth(moved, invert_transform(H), CAMERA, (96, 160), "maxpool", 80.0)
    assert np.mean(np.isclose(restored, truth, atol=1e-4)) > 0.995


def test_precompute_stage_on_the_synthetic_world(tmp_path: Path) -> None:
    overrides = ["synth.sequences=1", "synth.split=frames", "synth.frames=8", "synth.drives=0", "synth.width=96",
                 "synth.height=60", "synth.lidar=both", "precompute.input_height=32", "precompute.input_width=48",
                 "precompute.subsample_rate=2", "precompute.depth_encoding=linear"]
    small = [arg for override in overrides for arg in ("--set", override)]

    def run(*args: str) -> subprocess.CompletedProcess:
        command = [sys.executable, "-m", "pipeline", "--config", "tiny", "--workdir", "work", *small, *args]
        return subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=300)

    first = run("precompute")
    assert first.returncode == 0, first.stderr
    assert "synth: running" in first.stderr and "ingest: running" in first.stderr
    inputs = zarr.open_group(str(tmp_path / first.stdout.strip().split(": ", 1)[1]), mode="r")
    n = inputs["frames"].shape[0]
    assert n == 8 and inputs["rgb"].shape == (8, 32, 48, 3)
    assert inputs["offsets"][-1] == inputs["points"].shape[0] > 0
    for stage in ("50cm_5deg", "20cm_2deg"):
        for split in ("val", "test"):
            rows = inputs[f"splits/{split}"][:]
            assert inputs[f"eval/{stage}/{split}/perturbation"].shape == (len(rows), 6)
            assert inputs[f"eval/{stage}/{split}/depth"].shape == (len(rows), 32, 48)
    depth = inputs["eval/50cm_5deg/test/depth"][:]
    assert (depth > 0).mean() > 0.05
    assert inputs.attrs["depth_encoding"] == "linear"
    # near: the same perturbations, their depth images rendered with the near encoding (as training renders them)
    from pipeline.config import PrecomputeConfig, StageRange
    from pipeline.data.inputs import write_inputs
    from pipeline.data.store import open_store

    store_path = next((tmp_path / "work" / "ingest").glob("*/store.zarr"))
    ranges = [StageRange("50cm_5deg", 0.5, 5.0, 1), StageRange("20cm_2deg", 0.2, 2.0, 1)]
    write_inputs(tmp_path / "near.zarr", store_path, PrecomputeConfig(input_height=32, input_width=48,
                 subsample_rate=2, depth_encoding="near"), ranges)
    near = zarr.open_group(str(tmp_path / "near.zarr"), mode="r")
    assert near.attrs["depth_encoding"] == "near"
    table = near["eval/50cm_5deg/test/perturbation"][:]
    assert np.array_equal(table, inputs["eval/50cm_5deg/test/perturbation"][:])
    row = int(near["splits/test"][0])
    cloud = near["points"][int(near["offsets"][row]) : int(near["offsets"][row + 1])]
    camera = pc.StoreCameras(open_store(store_path)).camera(int(near["frames"][row]))
    expected = pc.perturbed_depth(cloud, pc.perturbation_matrix(table[0]), camera, (32, 48), "maxpool", 80.0, "near")
    assert np.array_equal(near["eval/50cm_5deg/test/depth"][0], expected)
    assert not np.array_equal(expected, depth[0])
    second = run("precompute")
    assert "precompute: cached" in second.stderr and "running" not in second.stderr
    changed = run("--set", "precompute.interpolation=none", "status")
    states = {line.split(maxsplit=1)[0]: line.split(maxsplit=1)[1] for line in changed.stdout.splitlines()}
    assert states["precompute"] == "stale (precompute.interpolation)"
    assert states["ingest"].startswith("cached")
    # The offsets pretraining gets fixed perturbations too (offsets only); the chain's ranges keep theirs.
    pretrain = run(
        "--set",
        "train.pretrain=[{name: offsets_pretrain, max_translation_m: 1.0, translation_axes: [x, z]}]",
        "precompute",
    )
    assert pretrain.returncode == 0, pretrain.stderr
    with_pretrain = zarr.open_group(str(tmp_path / pretrain.stdout.strip().split(": ", 1)[1]), mode="r")
    table = with_pretrain["eval/offsets_pretrain/val/perturbation"][:]
    assert table.shape == (len(with_pretrain["splits/val"][:]), 6)
    assert np.all(table[:, 3:] == 0) and np.all(np.abs(table[:, :3]) <= 1.0) and np.abs(table[:, :3]).max() > 0.5
    assert np.all(table[:, 1] == 0) and np.all(table[:, [0, 2]] != 0)  # translation_axes: x and z only
    for stage in ("50cm_5deg", "20cm_2deg"):
        assert np.array_equal(
            with_pretrain[f"eval/{stage}/test/perturbation"][:], inputs[f"eval/{stage}/test/perturbation"][:]
        )


def test_precompute_on_a_tree_built_from_the_real_rellis_example(realdata: Path, tmp_path: Path) -> None:
    from pipeline.config import load_config
    from pipeline.workflow.runner import Pipeline
    from stages import build_specs

    sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
    from bench_ingest import real_tree

    tree = real_tree(tmp_path / "tree", 6)
    config = load_config(None, [f"dataset.root={tree / 'Rellis-3D'}", "precompute.input_height=128",
                                "precompute.input_width=256"])
    outputs = Pipeline(config, tmp_path / "work", build_specs(config)).run(["precompute"])
    inputs = zarr.open_group(str(outputs["precompute"] / "inputs.zarr"), mode="r")
    assert inputs["frames"].shape[0] == 6 and inputs["rgb"].shape == (6, 128, 256, 3)
    # the real Velodyne scan: 4,879 points land in the image; culling keeps them all, and a few more
    row_points = int(inputs["offsets"][1] - inputs["offsets"][0])
    assert 4879 <= row_points < 37334
    assert inputs["eval/150cm_20deg/test/depth"].shape == (1, 128, 256)


def test_precompute_key_ignores_epochs_but_not_ranges(tmp_path):
    """Training a stage longer must not invalidate the inputs (and with them every trained stage); its range must."""
    from pipeline.config import config_from_dict
    from pipeline.workflow.runner import Pipeline
    from stages import build_specs

    def keys(stages):
        config = config_from_dict({"stages": stages})
        pipeline = Pipeline(config, tmp_path, build_specs(config))
        return [pipeline.key(name) for name in ("precompute", *(f"train.{s['name']}" for s in stages))]

    wide = {"name": "50cm_5deg", "max_translation_m": 0.5, "max_rotation_deg": 5.0, "epochs": 3}
    narrow = {"name": "20cm_2deg", "max_translation_m": 0.2, "max_rotation_deg": 2.0, "epochs": 3}
    base = keys([wide, narrow])
    longer = keys([wide, {**narrow, "epochs": 9}])
    assert longer[:2] == base[:2] and longer[2] != base[2]  # only the retrained stage changes
    assert keys([wide, {**narrow, "max_rotation_deg": 1.0}])[0] != base[0]
    assert keys([wide, {**narrow, "name": "20cm_1deg"}])[0] != base[0]


def test_precompute_key_names_the_depth_encoding_only_away_from_linear(tmp_path):
    """Inputs written before precompute.depth_encoding existed are linear ones and stay cached; near ones (and the
    networks trained on them) get their own keys."""
    from pipeline.config import load_config
    from pipeline.workflow.runner import Pipeline
    from stages import build_specs
    from stages.precompute import specs

    def keys(overrides):
        config = load_config(None, overrides)
        pipeline = Pipeline(config, tmp_path, build_specs(config))
        return pipeline.key("precompute"), pipeline.key("train.150cm_20deg")

    assert "depth_encoding" not in specs(load_config(None))[0].config["precompute"]
    assert keys(["precompute.depth_encoding=linear"]) == keys([])
    near = keys(["precompute.depth_encoding=near"])
    assert near[0] != keys([])[0] and near[1] != keys([])[1]


@pytest.fixture(scope="module")
def small_inputs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``inputs.zarr`` of a one-sequence synthetic world of six frames (written once for the module's tests)."""
    from pipeline.config import PrecomputeConfig, StageRange, SynthConfig
    from pipeline.data.ingest import write_store
    from pipeline.data.inputs import write_inputs
    from pipeline.data.rellis3d import index_rellis3d
    from pipeline.io import rellis_files as rf
    from pipeline.synth.dataset import write_world

    out = tmp_path_factory.mktemp("inputs")
    write_world(out, SynthConfig(sequences=1, frames=6, drives=0, lidar="both", width=96, height=60), jobs=2)
    write_store(out / "store.zarr", index_rellis3d(out, "vel", rf.RELLIS_DISTORTION), jobs=1, skip_errors=False)
    write_inputs(out / "inputs.zarr", out / "store.zarr", PrecomputeConfig(input_height=32, input_width=48),
                 [StageRange("50cm_5deg", 0.5, 5.0, 1)])
    return out / "inputs.zarr"


def test_every_array_of_the_inputs_carries_a_checksum(small_inputs: Path) -> None:
    from stages import precompute as precompute_stage
    from tests.data.test_ingest import _arrays_without_checksum

    assert _arrays_without_checksum(zarr.open_group(str(small_inputs), mode="r")) == []
    assert precompute_stage.VERSION >= 2  # version 1 wrote chunks without checksums: those inputs are rebuilt once


def test_consecutive_runs_keep_the_order_of_the_rows() -> None:
    from pipeline.data.inputs import consecutive_runs

    assert consecutive_runs(np.array([3, 4, 5, 9, 2, 3])) == [(3, 6), (9, 10), (2, 4)]
    assert consecutive_runs(np.array([7])) == [(7, 8)]
    assert consecutive_runs(np.array([], dtype=np.int64)) == []


def test_rows_read_in_runs_are_the_rows_read_one_by_one(small_inputs: Path) -> None:
    from pipeline.data.inputs import NetworkInputs

    inputs = NetworkInputs(small_inputs)
    rows = np.array([4, 5, 0, 2, 3])
    clouds, rgb = inputs.clouds(rows), inputs.rgb(rows)
    assert len(clouds) == 5 and rgb.shape[0] == 5
    for i, row in enumerate(rows):
        np.testing.assert_array_equal(clouds[i], inputs.clouds(np.array([row]))[0])
        assert torch.equal(rgb[i], inputs.rgb(np.array([row]))[0])
    assert len({len(c) for c in clouds}) > 1  # the clouds differ in size, so a misplaced split would show


@pytest.mark.parametrize("damage", ["flip", "truncate"])
def test_a_damaged_inputs_chunk_is_a_one_line_error_naming_it(small_inputs: Path, tmp_path: Path, damage: str) -> None:
    import shutil

    from pipeline.data.inputs import NetworkInputs
    from tests.data.test_ingest import one_line_corrupt_error

    path = shutil.copytree(small_inputs, tmp_path / "inputs.zarr")
    inputs = NetworkInputs(path)
    rows = inputs.rows("train")
    reads = {"rgb": (("c", "1", "0", "0", "0"), lambda: inputs.rgb(rows)),
             "points": (("c", "0", "0"), lambda: inputs.clouds(rows)),
             "eval/50cm_5deg/test/depth": (("c", "0", "0", "0"), lambda: inputs.depth("50cm_5deg", "test"))}
    for array, (chunk, read) in reads.items():
        chunk_file = path / array / Path(*chunk)
        good = chunk_file.read_bytes()
        if damage == "flip":
            chunk_file.write_bytes(good[:100] + bytes([good[100] ^ 0x01]) + good[101:])
        else:
            chunk_file.write_bytes(good[: len(good) // 2])
        with pytest.raises(InputError) as excinfo:
            read()
        message = one_line_corrupt_error(excinfo.value, chunk_file, "precompute")
        assert f"inputs.zarr/{array}/" in message and f"{array.rsplit('/', 1)[-1]} of " in message, message
        chunk_file.write_bytes(good)
