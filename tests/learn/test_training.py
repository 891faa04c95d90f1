"""Training and evaluation: metrics per axis, colour jitter, a training killed with SIGKILL resumes from its checkpoint,
and a first range started from a given model file (``train.init_weights``)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline.core.geometry import euler_xyz_to_matrix, invert_transform, make_transform, sample_perturbation
from pipeline.learn.evaluation import residual_errors, summarise
from pipeline.learn.training import color_jitter

SMALL = [
    "--config",
    "tiny",
    "--set",
    "synth.sequences=1",
    "--set",
    "synth.split=frames",
    "--set",
    "synth.frames=10",
    "--set",
    "synth.drives=0",
    "--set",
    "synth.width=96",
    "--set",
    "synth.height=60",
    "--set",
    "precompute.input_height=32",
    "--set",
    "precompute.input_width=48",
    "--set",
    "stages=[{name: s1, max_translation_m: 0.2, max_rotation_deg: 2.0, epochs: 4, lr_milestones: [2], lr_gamma: 0.5}]",
    "--set",  # the range's milestones, not tiny's cosine: the resume test checks the LR of every epoch
    "train.schedule=milestones",
    "--set",
    "train.warmup_steps=0",
    "--set",
    "train.lr=3e-4",
]


def test_errors_are_per_axis_over_frames_not_over_the_first_frames() -> None:
    E = np.stack([
        make_transform(euler_xyz_to_matrix(np.deg2rad(1.5), 0.0, 0.0), [0.01, 0.0, 0.0]),
        make_transform(euler_xyz_to_matrix(0.0, np.deg2rad(2.5), 0.0), [0.0, -0.03, 0.0]),
        make_transform(euler_xyz_to_matrix(0.0, 0.0, np.deg2rad(3.0)), [0.0, 0.0, 0.05]),
        np.eye(4),
    ])
    summary = summarise(residual_errors(E))
    assert summary["translation_cm"]["x"]["mean"] == pytest.approx(0.25)
    assert summary["translation_cm"]["y"]["mean"] == pytest.approx(0.75)
    assert summary["translation_cm"]["z"]["mean"] == pytest.approx(1.25)
    assert summary["rotation_deg"]["roll"]["mean"] == pytest.approx(0.375)
    assert summary["rotation_deg"]["pitch"]["mean"] == pytest.approx(0.625)
    assert summary["rotation_deg"]["yaw"]["mean"] == pytest.approx(0.75)
    assert summary["mean_translation_cm"] == pytest.approx(0.75) and summary["mean_rotation_deg"] == pytest.approx(
        1.75 / 3
    )
    assert summary["rotation_deg"]["yaw"]["rmse"] == pytest.approx(np.sqrt(9 / 4))
    assert summary["success_2.5cm_1deg"] == pytest.approx(0.25)  # only the identity
    assert summary["success_5cm_2deg"] == pytest.approx(0.5)  # the identity and the 1 cm / 1.5 deg frame


def test_the_exact_correction_leaves_no_error(rng: np.random.Generator) -> None:
    H = np.stack([sample_perturbation(rng, np.deg2rad(20), 1.5)[0] for _ in range(20)])
    C = invert_transform(H)
    errors = residual_errors(np.einsum("nij,njk->nik", C, H))
    assert errors["translation_cm"].max() < 1e-9 and errors["geodesic_deg"].max() < 1e-6
    baseline = summarise(residual_errors(H))
    assert 0.3 * 150 < baseline["mean_translation_cm"] < 0.7 * 150  # uniform in +-150 cm: mean |x| = 75 cm


def test_color_jitter_stays_in_range_and_zero_strength_is_identity() -> None:
    rgb = torch.rand(4, 3, 8, 8, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(color_jitter(rgb, 0.0, torch.Generator()), rgb)
    jittered = color_jitter(rgb, 0.1, torch.Generator().manual_seed(1))
    assert jittered.min() >= 0 and jittered.max() <= 1 and not torch.allclose(jittered, rgb)


def _calibpipe(cwd: Path, *args: str) -> subprocess.Popen:
    env = {**os.environ, "CALIBPIPE_QUIET": "1"}
    return subprocess.Popen([sys.executable, "-m", "pipeline", "--workdir", "work", *SMALL, *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def test_killed_training_resumes_from_its_last_checkpoint(tmp_path: Path) -> None:
    prepare = _calibpipe(tmp_path, "precompute")
    out, _ = prepare.communicate(timeout=300)
    assert prepare.returncode == 0, out
    proc = _calibpipe(tmp_path, "train", "--all-stages")
    deadline = time.monotonic() + 300
    metrics = None
    while time.monotonic() < deadline:
        found = list((tmp_path / "work" / "train").glob("*.partial/metrics.jsonl"))
        if found and len(found[0].read_text().splitlines()) >= 2:
            metrics = found[0]
            break
        time.sleep(0.05)
    assert metrics is not None, "training never finished two epochs"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert not [p for p in (tmp_path / "work" / "train").iterdir() if p.is_dir() and not p.name.endswith(".partial")]
    checkpointed = len(metrics.read_text().splitlines())  # read after the kill; never ahead of the checkpoint
    resumed = _calibpipe(tmp_path, "train", "--all-stages")
    out, _ = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, out
    assert f"resuming at epoch {checkpointed + 1} of 4" in out
    entry = next(p for p in (tmp_path / "work" / "train").iterdir() if p.is_dir() and not p.name.endswith(".partial"))
    lines = [json.loads(line) for line in (entry / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in lines] == [1, 2, 3, 4]
    assert [r["lr"] for r in lines] == [3e-4, 3e-4, 1.5e-4, 1.5e-4]  # the range's own schedule, kept across the resume
    assert all(r["val_mean_rotation_deg"] > 0 and r["val_x_cm"] > 0 for r in lines)  # scored on the fixed val set
    assert (entry / "model.pt").is_file() and (entry / "manifest.json").is_file()
    validation = torch.load(entry / "model.pt", weights_only=True)["validation"]  # what calibrate's axis mask reads
    checkpoint = torch.load(entry / "checkpoint.pt", weights_only=True)  # every file training writes reads back so
    assert checkpoint["epoch"] == 3 and [r["epoch"] for r in checkpoint["history"]] == [1, 2, 3, 4]
    assert validation["error"] == {"x": lines[-1]["val_x_cm"], "y": lines[-1]["val_y_cm"], "z": lines[-1]["val_z_cm"],
                                   "roll": lines[-1]["val_roll_deg"], "pitch": lines[-1]["val_pitch_deg"],
                                   "yaw": lines[-1]["val_yaw_deg"]}
    assert set(validation["baseline"]) == set(validation["error"]) and all(
        v > 0 for v in validation["baseline"].values()
    )
    import cv2

    curves = cv2.imread(str(entry / "curves.png"))
    assert curves is not None and curves.shape[1] == 720
    evaluation = _calibpipe(tmp_path, "evaluate")
    out, _ = evaluation.communicate(timeout=300)
    assert evaluation.returncode == 0, out
    assert "| after s1 |" in out and "| s1 no correction |" in out
    table = (next((tmp_path / "work" / "evaluate").glob("*/table.md"))).read_text()
    assert "| after s1 |" in table and "| s1 model |" in table
    metrics = json.loads(next((tmp_path / "work" / "evaluate").glob("*/metrics.json")).read_text())
    skipped = metrics["skipped_min_points"]
    assert metrics["min_points"] == 10 and set(skipped) == {"s1", "chain"}
    assert metrics["single"]["s1"]["model"]["frames"] == metrics["frames"] - skipped["s1"]
    assert metrics["chain"]["baseline"]["frames"] == metrics["frames"] - skipped["chain"]
    strict = _calibpipe(tmp_path, "--set", "evaluate.min_points=100000000", "evaluate", "--chain")
    out, _ = strict.communicate(timeout=300)  # every frame left out: an empty table, not a crash
    assert strict.returncode == 0, out
    chain_only = _calibpipe(tmp_path, "evaluate", "--chain")
    out, _ = chain_only.communicate(timeout=300)
    assert chain_only.returncode == 0 and "| after s1 |" in out and "| s1 model |" not in out, out
    single_only = _calibpipe(tmp_path, "evaluate", "--stage", "s1")
    out, _ = single_only.communicate(timeout=300)
    assert single_only.returncode == 0 and "| s1 model |" in out and "| after s1 |" not in out, out
    wrong = _calibpipe(tmp_path, "evaluate", "--stage", "s9")
    out, _ = wrong.communicate(timeout=300)
    assert wrong.returncode == 2 and "--stage s9: not a range of this config (s1)" in out

    # train.init_weights: the finished model starts a new first range, which is a new cache entry.
    tuned = _calibpipe(tmp_path, "--set", f"train.init_weights={entry / 'model.pt'}", "train", "--all-stages")
    out, _ = tuned.communicate(timeout=300)
    assert tuned.returncode == 0, out
    assert f"initialised from {entry / 'model.pt'}" in out
    assert len([p for p in (tmp_path / "work" / "train").iterdir() if p.is_dir()]) == 2
    missing = _calibpipe(tmp_path, "--set", "train.init_weights=nowhere/model.pt", "train", "--all-stages")
    out, _ = missing.communicate(timeout=300)
    assert missing.returncode == 1 and out.strip().splitlines() == ["error: nowhere/model.pt: no such model file"]


def test_init_weights_must_fit_the_configured_network(tmp_path: Path) -> None:
    from pipeline.config import config_from_dict
    from pipeline.learn.model.lccnet import LCCNet
    from pipeline.learn.model_file import ModelFileError, check_fits, model_contents, model_file_digest

    def write(config, name: str) -> Path:
        torch.manual_seed(0)
        path = tmp_path / name
        torch.save(model_contents(LCCNet.from_config(config), config.stages[0], "k", config, {}), path)
        return path

    small = {"precompute": {"input_height": 32, "input_width": 48}, "model": {"width_multiplier": 0.25}}
    config = config_from_dict(small)
    path = write(config, "fits.pt")
    check_fits(path, config_from_dict({**small, "train": {"init_weights": str(path)}}))  # fits: no error
    first = model_file_digest(path)
    assert first["init_weights"] == str(path.resolve()) and len(first["sha256"]) == 64
    torch.save({**torch.load(path, weights_only=True), "stage": "other"}, path)  # same weights, new file content
    assert model_file_digest(path)["sha256"] != first["sha256"]
    wide = write(config_from_dict({**small, "model": {"width_multiplier": 0.5}}), "wide.pt")
    with pytest.raises(
        ModelFileError,
        match=r"train.init_weights: .*wide.pt does not fit this config's network "
        r"\(rgb_encoder.conv1.weight: \(32, 3, 7, 7\) in the file, \(16, 3, 7, 7\) here",
    ):
        check_fits(wide, config_from_dict({**small, "train": {"init_weights": str(wide)}}))


def test_training_order_puts_the_offsets_pretraining_first_and_outside_the_chain() -> None:
    from pipeline.config import config_from_dict, trained_ranges
    from pipeline.errors import ConfigError
    from stages.train import training_order

    stages = [{"name": "a", "max_translation_m": 0.5, "max_rotation_deg": 5.0}, {"name": "b", "max_translation_m": 0.2,
                                                                                  "max_rotation_deg": 2.0}]
    plain = config_from_dict({"stages": stages})
    assert [(s.name, p) for s, p in training_order(plain)] == [("a", None), ("b", "train.a")]
    phases = [
        {"name": "p_xz", "max_translation_m": 1.2, "epochs": 7, "translation_axes": ["x", "z"]},
        {"name": "p_xyz"},
    ]
    config = config_from_dict({"stages": stages, "train": {"pretrain": phases}})
    assert [(s.name, p) for s, p in training_order(config)] == [
        ("p_xz", None), ("p_xyz", "train.p_xz"), ("a", "train.p_xyz"), ("b", "train.a")]
    ranges = trained_ranges(config)  # the phases last, so the chain's fixed perturbations keep their seeds
    assert [s.name for s in ranges] == ["a", "b", "p_xz", "p_xyz"]
    assert (ranges[2].max_translation_m, ranges[2].max_rotation_deg, ranges[2].epochs) == (1.2, 0.0, 7)
    assert ranges[2].translation_axes == ("x", "z") and ranges[3].translation_axes == ("x", "y", "z")
    assert (ranges[3].max_translation_m, ranges[3].epochs) == (1.5, 60)  # the defaults of a phase
    alone = config_from_dict({"stages": stages, "train": {"pretrain": phases, "init_from_previous": False}})
    assert [(s.name, p) for s, p in training_order(alone)] == [
        ("p_xz", None), ("p_xyz", "train.p_xz"), ("a", "train.p_xyz"), ("b", None)]
    for taken in ("a", "p_xz"):
        clash = config_from_dict({"stages": stages, "train": {"pretrain": [phases[0], {"name": taken}]}})
        with pytest.raises(
            ConfigError, match=f"train.pretrain.1.name: '{taken}' is already the name of a range or phase"
        ):
            trained_ranges(clash)


def test_training_perturbations_offset_only_the_stage_translation_axes() -> None:
    from pipeline.config import StageRange
    from pipeline.learn.training import _random_perturbations

    stage = StageRange("xz", 1.0, 5.0, 1, ("x", "z"))
    H = _random_perturbations(64, stage, torch.Generator().manual_seed(3))
    assert torch.all(H[:, 1, 3] == 0) and torch.all(H[:, [0, 2], 3] != 0)
    assert torch.all(torch.diagonal(H[:, :3, :3], dim1=1, dim2=2) < 1.0)  # the rotations are still drawn


def test_a_range_may_give_its_own_lr_schedule() -> None:
    from pipeline.config import config_from_dict
    from pipeline.learn.schedule import lr_schedule

    config = config_from_dict({"train": {"lr_milestones": [5], "lr_gamma": 0.5}, "stages": [
        {"name": "a"}, {"name": "b", "lr_milestones": [20, 30], "lr_gamma": 0.3}, {"name": "c", "lr_milestones": []}]})
    a, b, c = config.stages
    assert lr_schedule(a, config) == ((5,), 0.5)
    assert lr_schedule(b, config) == ((20, 30), 0.3)
    assert lr_schedule(c, config) == ((), 0.5)  # an empty list is a constant LR, not "use train's"


def test_offsets_pretraining_initialises_the_first_range_and_stays_out_of_the_chain(tmp_path: Path) -> None:
    options = ["--set", "train.pretrain=[{name: p_xz, epochs: 1, translation_axes: [x, z]}, {name: p_xyz, epochs: 1}]",
               "--set", "stages.0.epochs=1"]
    train = _calibpipe(tmp_path, *options, "train", "--all-stages")
    out, _ = train.communicate(timeout=300)
    assert train.returncode == 0, out
    assert "train.p_xz: running" in out and "train.p_xyz: running" in out
    entries = {
        json.loads(p.read_text())["stage"]: p.parent for p in (tmp_path / "work" / "train").glob("*/manifest.json")
    }
    assert set(entries) == {"train.p_xz", "train.p_xyz", "train.s1"}
    assert f"initialised from work/train/{entries['train.p_xz'].name}/model.pt" in out
    assert f"initialised from work/train/{entries['train.p_xyz'].name}/model.pt" in out
    state = torch.load(entries["train.p_xz"] / "model.pt", weights_only=True)
    assert state["max_rotation_deg"] == 0.0 and state["max_translation_m"] == 1.5
    assert state["validation"]["baseline"]["y"] == 0.0 < state["validation"]["baseline"]["x"]  # x and z only
    # SCL (on in the tiny config): a phase without rotations has no rotation classes to contrast, a range has both
    phase_record = json.loads((entries["train.p_xz"] / "metrics.jsonl").read_text().splitlines()[0])
    range_record = json.loads((entries["train.s1"] / "metrics.jsonl").read_text().splitlines()[0])
    assert "loss_scl_translation" in phase_record and "loss_scl_rotation" not in phase_record
    assert {"loss_scl_translation", "loss_scl_rotation"} <= set(range_record)
    # network inputs an epoch: b^2 per pair in a range, b (= 2 in tiny) per pair in a phase, over the same pairs
    assert range_record["samples"] == 2 * phase_record["samples"] > 0 and range_record["samples_per_s"] > 0
    evaluation = _calibpipe(tmp_path, *options, "evaluate")
    out, _ = evaluation.communicate(timeout=300)
    assert evaluation.returncode == 0, out
    assert "| after s1 |" in out and not any(
        f"| {row}" in out for row in ("p_xz", "p_xyz", "after p_xz", "after p_xyz")
    )


def test_the_train_key_leaves_out_the_scl_settings_when_scl_is_off() -> None:
    from pipeline.config import config_from_dict
    from stages.train import specs

    def material(scl: dict, train: dict) -> dict:
        return specs(config_from_dict({"scl": scl, "train": train}))[0].config

    off = material({"enabled": False}, {})
    assert off == material({"enabled": False, "temperature": 0.5}, {"scl_batch_size": 2, "threads": 3})
    assert off["scl"] == {"enabled": False} and "scl_batch_size" not in off["train"]
    on = material({"enabled": True}, {})
    assert on != material({"enabled": True}, {"scl_batch_size": 2})
    assert on != material({"enabled": True, "temperature": 0.5}, {})
    assert on == material({"enabled": True}, {"threads": 3})  # threads never change what is trained


def _small_frames(n: int):
    from pipeline.learn.training import FrameSet
    from pipeline.synth.rig import rellis_camera

    rng = np.random.default_rng(0)
    camera = rellis_camera(96, 60)
    return FrameSet(rgb=torch.rand(n, 3, 32, 48, generator=torch.Generator().manual_seed(0)),
                    points=torch.from_numpy(rng.uniform([-5, -1, 2], [5, 1, 20], (n * 500, 3)).astype(np.float32)),
                    offsets=np.arange(n + 1) * 500, K=torch.from_numpy(np.repeat(camera.K[None], n, 0)),
                    D=torch.from_numpy(np.repeat(camera.D[None], n, 0)), native_size=(96, 60), rows=np.arange(n))


def _small_config(*overrides: str):
    from pipeline.config import load_config

    return load_config(Path(__file__).resolve().parents[2] / "configs" / "tiny.yaml",
                       ["precompute.input_height=32", "precompute.input_width=48", "train.scl_batch_size=2",
                        *overrides])


def _recording_network(config, seen: list):
    from pipeline.learn.model.lccnet import LCCNet
    from pipeline.learn.training import StepNetwork

    class Recording(StepNetwork):
        def forward(self, rgb, depth, rgb_index):
            seen.append((rgb.shape[0], depth.shape[0], rgb_index.tolist()))
            return super().forward(rgb, depth, rgb_index)

    torch.manual_seed(0)
    return Recording(LCCNet.from_config(config, load_rgb_weights=False), config.scl.feature_layer,
                     config.scl.projection_dim)


def test_an_scl_step_composes_b3_inputs_in_a_range_and_b2_in_a_phase() -> None:
    from pipeline.config import StageRange
    from pipeline.learn.training import training_step

    config = _small_config()
    seen = []
    frames = _small_frames(3)
    network = _recording_network(config, seen)
    phase = StageRange("phase", 1.5, 0.0, 1)
    _, phase_logs = training_step(network, frames, np.array([0, 2]), phase, config, torch.Generator().manual_seed(1),
                                  torch.device("cpu"))
    _, range_logs = training_step(network, frames, np.array([0, 2]), config.stages[0], config,
                                  torch.Generator().manual_seed(1), torch.device("cpu"))
    assert seen == [(2, 4, [0, 0, 1, 1]), (2, 8, [0, 0, 0, 0, 1, 1, 1, 1])]  # each image encoded once
    assert "loss_scl_rotation" not in phase_logs and "loss_scl_rotation" in range_logs


def test_a_phase_trained_with_scl_has_its_own_code_version() -> None:
    from pipeline.config import config_from_dict
    from stages.train import SCL_PHASE_VERSION, VERSION, specs

    def versions(scl: bool) -> dict[str, int]:
        config = config_from_dict({"scl": {"enabled": scl}, "stages": [{"name": "r"}],
                                   "train": {"pretrain": [{"name": "p"}]}})
        return {spec.name: spec.version for spec in specs(config)}

    assert versions(True) == {"train.p": SCL_PHASE_VERSION, "train.r": VERSION} and SCL_PHASE_VERSION != VERSION
    assert versions(False) == {"train.p": VERSION, "train.r": VERSION}


def test_an_scl_step_stacks_its_groups_each_with_its_own_pairs() -> None:
    from pipeline.learn.training import training_step

    config = _small_config("train.scl_groups=3")
    seen = []
    network = _recording_network(config, seen)
    # 7 pairs for 3 groups of b = 2: the short step keeps 6, two per group, each encoded once
    _, logs = training_step(network, _small_frames(7), np.arange(7), config.stages[0], config,
                            torch.Generator().manual_seed(1), torch.device("cpu"))
    assert seen == [(6, 24, [q * 2 + i for q in range(3) for i in (0, 1) for _ in range(4)])]
    assert {"loss_scl_rotation", "loss_scl_translation"} <= set(logs)


def test_the_projection_heads_feed_scl_and_a_range_scales_its_weight() -> None:
    import dataclasses

    from pipeline.learn.training import training_step

    config = _small_config("scl.projection_dim=8")
    seen = []
    network = _recording_network(config, seen)
    assert network.projection is not None and network.projection.translation[-1].out_features == 8
    frames = _small_frames(2)
    stage = config.stages[0]

    def step(weight):
        return training_step(network, frames, np.arange(2), dataclasses.replace(stage, scl_weight=weight), config,
                             torch.Generator().manual_seed(1), torch.device("cpu"))

    loss_off, logs_off = step(0.0)
    loss_on, logs_on = step(2.0)
    assert loss_off.item() == pytest.approx(logs_off["loss_calibration"] * 0.5 + logs_off["loss_cloud"] * 0.5, rel=1e-5)
    scl_part = 2.0 * (config.scl.weight_rotation * logs_on["loss_scl_rotation"]
                      + config.scl.weight_translation * logs_on["loss_scl_translation"])
    assert loss_on.item() - loss_off.item() == pytest.approx(scl_part, rel=1e-4)
    loss_on.backward()  # the heads learn from SCL
    assert network.projection.rotation[0].weight.grad.abs().sum() > 0


def test_the_gradient_probe_reports_scl_against_the_regression() -> None:
    from pipeline.learn.training import scl_gradient_ratio, training_step

    features = torch.tensor([[1.0, 2.0], [3.0, 4.0]], requires_grad=True)
    regression = (features ** 2).sum()  # gradient 2 f: norm 2 * sqrt(30)
    contrastive = 3.0 * features.sum()  # gradient 3 everywhere: norm 6
    assert scl_gradient_ratio(regression, contrastive, features) == pytest.approx(6.0 / (2.0 * 30 ** 0.5), rel=1e-6)
    assert scl_gradient_ratio(features.detach().sum() * 0 + 1.0 + 0 * features.sum(), contrastive, features) == \
        float("inf")

    config = _small_config()
    network = _recording_network(config, [])
    _, logs = training_step(network, _small_frames(2), np.arange(2), config.stages[0], config,
                            torch.Generator().manual_seed(1), torch.device("cpu"), probe_gradients=True)
    assert logs["scl_gradient_ratio_rotation"] > 0 and logs["scl_gradient_ratio_translation"] > 0
    _, quiet = training_step(network, _small_frames(2), np.arange(2), config.stages[0], config,
                             torch.Generator().manual_seed(1), torch.device("cpu"))
    assert not any(k.startswith("scl_gradient_ratio") for k in quiet)


def test_the_new_scl_options_join_the_train_key_only_when_set() -> None:
    from pipeline.config import config_from_dict
    from stages.train import specs

    def key_material(**sections) -> dict:
        return specs(config_from_dict({"stages": [{"name": "r"}], **sections}))[0].config

    base = key_material()
    assert "scl_groups" not in base["train"] and "projection_dim" not in base["scl"]
    assert "scl_weight" not in base["stage"] and "scl_temperature" not in base["stage"]
    assert key_material(train={"scl_groups": 4})["train"]["scl_groups"] == 4
    assert key_material(scl={"projection_dim": 64})["scl"]["projection_dim"] == 64
    assert key_material(stages=[{"name": "r", "scl_weight": 0.5}])["stage"]["scl_weight"] == 0.5
    assert "scl_groups" not in key_material(scl={"enabled": False}, train={"scl_groups": 4})["train"]


def test_overlapped_rendering_prepares_the_same_steps_on_a_worker_thread() -> None:
    import threading

    from pipeline.learn.training import prepare_step, prepared_steps

    config = _small_config("train.scl_groups=2")
    frames = _small_frames(6)
    batches = [np.array([0, 1, 2, 3]), np.array([4, 5, 0, 1]), np.array([2, 3])]

    def run(overlap: bool):
        generator = torch.Generator().manual_seed(3)
        threads = []

        def prepare(items):
            threads.append(threading.current_thread().name)
            return prepare_step(frames, items, config.stages[0], config, generator, torch.device("cpu"))

        return list(prepared_steps(batches, prepare, overlap)), threads, generator.get_state()

    sequential, seq_threads, seq_state = run(False)
    overlapped, ovl_threads, ovl_state = run(True)
    assert len(overlapped) == 3 and torch.equal(seq_state, ovl_state)
    for (items_a, a), (items_b, b) in zip(sequential, overlapped, strict=True):
        assert np.array_equal(items_a, items_b)
        for name in ("H", "depth", "rgb", "pair", "points"):
            assert torch.equal(getattr(a, name), getattr(b, name)), name
    assert overlapped[0][1].composition.groups == 2 and overlapped[2][1].composition.groups == 1
    assert set(seq_threads) == {threading.current_thread().name}
    assert all(name.startswith("calibpipe-render") for name in ovl_threads)


@pytest.mark.parametrize(("every_s", "drawn"), [(0.0, [1, 2, 3, 4]), (float("inf"), [1, 4])])
def test_the_curves_are_drawn_after_the_first_and_last_epochs_and_at_most_so_often_between(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, every_s: float, drawn: list[int]
) -> None:
    from pipeline.config import StageRange
    from pipeline.learn import training

    frames = _small_frames(4)
    monkeypatch.setattr(training, "load_frames", lambda *args: frames)
    monkeypatch.setattr(training, "load_validation", lambda *args: None)
    monkeypatch.setattr(training, "validation_baseline", lambda validation: {})
    monkeypatch.setattr(training, "validation_errors", lambda *args: {})
    monkeypatch.setattr(training, "CURVES_EVERY_S", every_s)
    history_lengths: list[int] = []
    monkeypatch.setattr(training, "plot_curves", lambda history, *args, **kwargs: history_lengths.append(len(history)))
    config = _small_config("train.scl_groups=1")
    stage = StageRange("s1", 0.5, 5.0, 4)
    training.train_stage(tmp_path, tmp_path / "inputs.zarr", tmp_path / "store.zarr", stage, config, None, "key",
                         torch.device("cpu"), log=lambda message: None)
    assert history_lengths == drawn
    assert len((tmp_path / training.METRICS).read_text().splitlines()) == 4  # the metrics every epoch regardless
