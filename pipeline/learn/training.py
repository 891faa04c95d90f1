"""Training one miscalibration stage of MPSCL: LCCNet + depth interpolation + SCL with the b^3 batch composition.

Data: the precompute output (RGB at network size, ground-truth camera-frame clouds) and the native cameras of the
ingest store. Every step samples fresh perturbations in the stage's range and re-projects the depth images on the
training device (:func:`pipeline.core.depth.network_depth`), as LCCNet does. The offsets are drawn only on the stage's
``translation_axes`` (the others stay 0). Adam (or AdamW); the LR decays at the stage's ``lr_milestones`` by its
``lr_gamma``, or at ``train``'s where the stage gives none, or follows a warm-up and a cosine per step
(:mod:`pipeline.learn.schedule`).

A step with SCL on (``scl.enabled``) takes ``b = train.scl_batch_size`` (image, cloud) pairs and ``b`` rotations and
``b`` translations and builds all ``b^3`` inputs of the paper's Table 1 (:mod:`pipeline.learn.composition`). Each of the
``b`` images is encoded once and its features are reused for its ``b^2`` compositions (``b`` in a phase, below). The
loss is LCCNet's ``(1 - w_pc) * calibration + w_pc * cloud distance`` over the ``b^3`` samples plus
``scl.weight_rotation * scl(rotation features, rotation labels) + scl.weight_translation * scl(translation features,
translation labels)`` on the L2-normalised branch embeddings (``scl.feature_layer: branch``) or on ``fc1`` for both. A
pretraining phase (no rotation) composes ``b^2`` inputs, every pair with every translation (``compose(b,
rotations=1)``): ``b`` identity rotations would only repeat each input ``b`` times. It has no rotation term: contrasting
identical rotations under different labels would push apart what should not be told apart. With SCL off a step takes
``train.batch_size`` pairs, each with its own perturbation.

After every epoch the model is scored on the stage's fixed validation perturbations (mean absolute error per axis,
``val_*`` in ``metrics.jsonl``, beside the epoch's training ``seconds``, its network inputs ``samples``, every process
together, and ``samples_per_s``). ``curves.png`` (:mod:`pipeline.learn.plots`) draws, against the epoch, the training
losses on a log axis, then the validation error per offset axis (cm) and per angle (degrees), each beside its dashed
no-correction baseline (the mean absolute validation perturbation, :func:`validation_baseline`). With
``train.tensorboard`` the same scalars go to ``tensorboard/`` in the stage's folder (:mod:`pipeline.learn.scalar_log`).
``curves.png`` is redrawn after the first and the last epoch and after any epoch ending ``CURVES_EVERY_S`` or more
after the last drawing (a drawing costs about 0.6 s: every epoch of the demo's would add 10 s); ``metrics.jsonl`` is
rewritten every epoch.

Conventions: perturbations ``H`` act on camera-frame points (``p_mis = H @ p_cam``); the network predicts the
correction ``C ≈ H^-1`` (:mod:`pipeline.core.geometry`). Colour jitter multiplies brightness, contrast and saturation by
factors uniform in ``1 ± train.color_jitter`` per image (LCCNet: torchvision ColorJitter(0.1, 0.1, 0.1)).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch.nn.parallel import DistributedDataParallel

from pipeline.config import Config, StageRange
from pipeline.core.atomic_files import write_text_atomic
from pipeline.core.depth import CameraTensor, network_depth
from pipeline.core.progress import progress_bar
from pipeline.data import store
from pipeline.data.inputs import NetworkInputs
from pipeline.learn import distributed
from pipeline.learn.composition import (
    Composition,
    compose,
    compose_perturbations,
    sample_rotations,
    sample_translations,
)
from pipeline.learn.evaluation import AXES_R, AXES_T, corrections, residual_errors
from pipeline.learn.losses import scl, total_loss
from pipeline.learn.model.lccnet import LCCNet
from pipeline.learn.model_file import MODEL_FILE, model_contents, read_torch_file, save_torch_atomic
from pipeline.learn.plots import plot_curves
from pipeline.learn.projection import ProjectionHeads
from pipeline.learn.scalar_log import log_epoch, open_scalar_log
from pipeline.learn.schedule import make_optimizer, make_scheduler

CHECKPOINT = "checkpoint.pt"
METRICS = "metrics.jsonl"
CURVES = "curves.png"
CURVES_EVERY_S = 30.0  # curves.png redrawn at most this often between the first and the last epoch


@dataclass
class FrameSet:
    """One split of the precomputed inputs, held in memory as tensors (CPU)."""

    rgb: torch.Tensor  # (M, 3, h, w) float32 in [0, 1]
    points: torch.Tensor  # (Q, 3) float32 camera frame, ground truth
    offsets: np.ndarray  # (M + 1,) int64
    K: torch.Tensor  # (M, 3, 3) float64 native intrinsics
    D: torch.Tensor  # (M, 5) float64
    native_size: tuple[int, int]  # (width, height) shared by the frames
    rows: np.ndarray  # (M,) rows of inputs.zarr

    def __len__(self) -> int:
        return len(self.rows)

    def batch_points(self, items: np.ndarray, pair: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Flat points and their sample index for samples whose pair is ``pair[n]`` (an index into ``items``)."""
        chunks, index = [], []
        for n, p in enumerate(pair.tolist()):
            i = int(items[p])
            chunk = self.points[self.offsets[i] : self.offsets[i + 1]]
            chunks.append(chunk)
            index.append(torch.full((len(chunk),), n, dtype=torch.long))
        return torch.cat(chunks), torch.cat(index)


def load_frames(inputs_path: Path, store_path: Path, split: str) -> FrameSet:
    inputs = NetworkInputs(inputs_path)
    source = store.open_store(store_path)
    rows = inputs.rows(split)
    frames = inputs.frames(rows)
    clouds = inputs.clouds(rows)
    offsets = np.cumsum([0] + [len(c) for c in clouds])
    sequence = store.read(source["sequence"], slice(None), "sequence ids")[frames] if len(frames) else np.zeros(
        0, np.int64)
    image_sizes = store.read(source["image_size"], slice(None), "image sizes")
    sizes = {tuple(int(v) for v in image_sizes[int(f)]) for f in frames}
    if len(sizes) > 1:
        raise ValueError(f"training needs one native image size per split, found {sorted(sizes)}")
    return FrameSet(
        rgb=inputs.rgb(rows),
        points=torch.from_numpy(np.concatenate(clouds) if clouds else np.zeros((0, 3), np.float32)),
        offsets=np.asarray(offsets, dtype=np.int64),
        K=torch.from_numpy(store.read(source["sequences/K"], slice(None), "camera matrices")[sequence]),
        D=torch.from_numpy(store.read(source["sequences/D"], slice(None), "distortion coefficients")[sequence]),
        native_size=next(iter(sizes)) if sizes else (1, 1),
        rows=rows,
    )


def color_jitter(rgb: torch.Tensor, strength: float, generator: torch.Generator) -> torch.Tensor:
    """Brightness, contrast and saturation each scaled by ``U(1 - s, 1 + s)`` per image; result clipped to [0, 1]."""
    if strength <= 0:
        return rgb
    b = rgb.shape[0]
    factors = 1.0 + (torch.rand(3, b, 1, 1, 1, generator=generator) * 2 - 1) * strength
    out = rgb * factors[0]
    mean = out.mean(dim=(1, 2, 3), keepdim=True)
    out = (out - mean) * factors[1] + mean
    gray = (0.299 * out[:, :1] + 0.587 * out[:, 1:2] + 0.114 * out[:, 2:3])
    out = (out - gray) * factors[2] + gray
    return out.clamp_(0.0, 1.0)


def _cameras(frames: FrameSet, items: np.ndarray, pair: torch.Tensor, device: torch.device) -> CameraTensor:
    idx = torch.as_tensor(items, dtype=torch.long)[pair]
    width, height = frames.native_size
    return CameraTensor(frames.K[idx].to(device), frames.D[idx].to(device), None, height, width)


def _random_perturbations(n: int, stage: StageRange, generator: torch.Generator) -> torch.Tensor:
    R = sample_rotations(n, math.radians(stage.max_rotation_deg), generator, dtype=torch.float64)
    t = sample_translations(n, stage.max_translation_m, generator, axes=stage.translation_axes, dtype=torch.float64)
    H = torch.eye(4, dtype=torch.float64).repeat(n, 1, 1)
    H[:, :3, :3] = R
    H[:, :3, 3] = t
    return H


class StepNetwork(torch.nn.Module):
    """One training forward pass as a module: encode the step's distinct images once, then run the network on every
    (image index, depth) sample. A module so that :class:`~torch.nn.parallel.DistributedDataParallel` can wrap the
    whole pass (it synchronises gradients only for what runs inside a wrapped ``forward``).

    The output adds ``scl_rotation`` and ``scl_translation``: the features SCL contrasts (``scl.feature_layer``),
    through the :class:`~pipeline.learn.projection.ProjectionHeads` when ``scl.projection_dim`` > 0."""

    def __init__(self, model: LCCNet, feature_layer: str = "branch", projection_dim: int = 0) -> None:
        super().__init__()
        self.model = model
        self.feature_layer = feature_layer
        feature_dim = model.branch_dim if feature_layer == "branch" else model.fc1_dim
        self.projection = ProjectionHeads(feature_dim, projection_dim) if projection_dim else None

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor, rgb_index: torch.Tensor) -> dict[str, torch.Tensor]:
        out = self.model.forward_from_rgb_features(self.model.encode_rgb(rgb), depth, rgb_index=rgb_index)
        if self.feature_layer == "branch":
            rotation, translation = out["rotation_feature"], out["translation_feature"]
        else:
            rotation = translation = out["fc1"]
        out["representation_rotation"], out["representation_translation"] = rotation, translation
        if self.projection is not None:
            rotation, translation = self.projection(rotation, translation)
        out["scl_rotation"], out["scl_translation"] = rotation, translation
        return out


def _gradient_norm(value: torch.Tensor, wrt: torch.Tensor) -> float:
    (grad,) = torch.autograd.grad(value, wrt, retain_graph=True, allow_unused=True)
    return 0.0 if grad is None else float(grad.norm())


def scl_gradient_ratio(regression: torch.Tensor, contrastive: torch.Tensor, features: torch.Tensor) -> float:
    """``|d contrastive / d features| / |d regression / d features|`` (Frobenius norms over the batch): how hard the
    weighted SCL term pulls on the features the regression reads, against the regression itself (the learning
    review's check: about 1 at 50 cm / 5 deg with LCCNet's settings). ``inf`` when the regression's is 0."""
    reg = _gradient_norm(regression, features)
    return _gradient_norm(contrastive, features) / reg if reg > 0 else math.inf


def _scl_terms(out: dict[str, torch.Tensor], composition: Composition, stage: StageRange, config: Config,
               regression: torch.Tensor, logs: dict[str, float], probe_gradients: bool) -> torch.Tensor:
    """The weighted SCL terms of a composed step (the range's ``scl_weight`` and ``scl_temperature`` over the ``scl``
    section's); their values, and with ``probe_gradients`` their :func:`scl_gradient_ratio`, go into ``logs``."""
    weight = 1.0 if stage.scl_weight is None else stage.scl_weight
    temperature = config.scl.temperature if stage.scl_temperature is None else stage.scl_temperature
    device = out["scl_translation"].device
    terms = [("translation", composition.translation_labels, config.scl.weight_translation)]
    if stage.max_rotation_deg > 0:  # a pretraining phase has one rotation, the identity: nothing to contrast
        terms.append(("rotation", composition.rotation_labels, config.scl.weight_rotation))
    total = torch.zeros((), device=device)
    for name, labels, lam in terms:
        value = scl(F.normalize(out[f"scl_{name}"], dim=1), labels.to(device), temperature)
        logs[f"loss_scl_{name}"] = value.item()
        if probe_gradients:
            logs[f"scl_gradient_ratio_{name}"] = scl_gradient_ratio(regression, weight * lam * value,
                                                                    out[f"representation_{name}"])
        total = total + weight * lam * value
    return total


@dataclass
class StepInputs:
    """Everything a step's forward pass needs, made before it (:func:`prepare_step`): on ``device``."""

    H: torch.Tensor  # (N, 4, 4) float32 the N samples' perturbations, p_mis = H @ p_cam
    points: torch.Tensor  # (Q, 3) float32 ground-truth camera-frame points of the samples, flat
    sample: torch.Tensor  # (Q,) int64 the sample of each point
    depth: torch.Tensor  # (N, 1, h, w) network-input depth of the perturbed clouds
    rgb: torch.Tensor  # (P, 3, h, w) the step's distinct images, colour-jittered
    pair: torch.Tensor  # (N,) int64 the image (row of rgb) of each sample
    composition: Composition | None  # the b^3 groups with SCL on, else None


def prepare_step(frames: FrameSet, items: np.ndarray, stage: StageRange, config: Config, generator: torch.Generator,
                 device: torch.device) -> StepInputs:
    """Draw a step's perturbations and render its depth images (no network): the part of a step that
    :func:`prepared_steps` runs beside the previous step's forward and backward pass. With SCL on, ``len(items)`` is
    ``train.scl_groups`` times ``b``: the step composes ``scl_groups`` b^3 groups
    (:func:`~pipeline.learn.composition.compose`)."""
    p, t = config.precompute, config.train
    b = len(items)
    if config.scl.enabled:
        groups = max(1, min(t.scl_groups, b // t.scl_batch_size))  # a short last step keeps what it can
        b = b // groups
        items = items[: groups * b]
        rotations = b if stage.max_rotation_deg > 0 else 1
        composition = compose(b, rotations=rotations, groups=groups)
        R = sample_rotations(groups * rotations, math.radians(stage.max_rotation_deg), generator, dtype=torch.float64)
        T = sample_translations(groups * b, stage.max_translation_m, generator, axes=stage.translation_axes,
                                dtype=torch.float64)
        H = compose_perturbations(R, T, composition)
        pair = composition.pair
    else:
        composition = None
        H = _random_perturbations(b, stage, generator)
        pair = torch.arange(b)
    points, sample = frames.batch_points(items, pair)
    H_dev = H.to(device=device, dtype=torch.float32)
    points = points.to(device)
    sample = sample.to(device)
    moved = torch.einsum("nij,nj->ni", H_dev[sample, :3, :3], points) + H_dev[sample, :3, 3]
    depth = network_depth(moved, sample, _cameras(frames, items, pair, device), (p.input_height, p.input_width),
                          p.interpolation, p.max_depth_m, p.depth_encoding)
    rgb = color_jitter(frames.rgb[torch.as_tensor(items)], t.color_jitter, generator).to(device)
    return StepInputs(H_dev, points, sample, depth, rgb, pair.to(device), composition)


def prepared_steps(batches: list[np.ndarray], prepare: Callable[[np.ndarray], StepInputs],
                   overlap: bool) -> Iterator[tuple[np.ndarray, StepInputs]]:
    """``(items, prepare(items))`` for each step's pairs in order. With ``overlap`` the next step is prepared on a
    worker thread while the caller computes the current one (torch releases the GIL in its kernels); one worker
    prepares the steps in order, so the random draws are those of a sequential run."""
    if not overlap:
        for items in batches:
            yield items, prepare(items)
        return
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="calibpipe-render") as pool:
        pending = pool.submit(prepare, batches[0]) if batches else None
        for k, items in enumerate(batches):
            inputs = pending.result()
            pending = pool.submit(prepare, batches[k + 1]) if k + 1 < len(batches) else None
            yield items, inputs


def training_step(network: torch.nn.Module, frames: FrameSet, items: np.ndarray, stage: StageRange, config: Config,
                  generator: torch.Generator, device: torch.device, probe_gradients: bool = False,
                  inputs: StepInputs | None = None) -> tuple[torch.Tensor, dict[str, float]]:
    """Loss of one step on the pairs ``items`` (indices into ``frames``); ``network`` is a :class:`StepNetwork`
    (possibly wrapped in DistributedDataParallel); ``inputs`` when :func:`prepare_step` already ran (else it runs
    here). With ``probe_gradients`` the logs add :func:`scl_gradient_ratio` of each SCL term."""
    t = config.train
    if inputs is None:
        inputs = prepare_step(frames, items, stage, config, generator, device)
    out = network(inputs.rgb, inputs.depth, inputs.pair)
    scale = (stage.max_translation_m, math.radians(stage.max_rotation_deg)) if t.loss == "range" else None
    parts = total_loss(out["translation"], out["quaternion_xyzw"], inputs.H, inputs.points, inputs.sample,
                       t.weight_translation, t.weight_rotation, t.weight_point_cloud, scale)
    loss = parts["total"]
    logs = {"loss_calibration": parts["calibration"].item(), "loss_cloud": parts["cloud_distance"].item()}
    if inputs.composition is not None:
        loss = loss + _scl_terms(out, inputs.composition, stage, config, parts["total"], logs, probe_gradients)
    logs["loss"] = loss.item()
    return loss, logs


@dataclass
class ValidationSet:
    """The stage's validation frames under their fixed perturbations, read from ``inputs.zarr`` once per stage."""

    rgb: torch.Tensor  # (n, 3, h, w) float32 in [0, 1]
    depth: torch.Tensor  # (n, 1, h, w) network-input depth under the perturbations
    H: np.ndarray  # (n, 4, 4) the perturbations, p_mis = H @ p_cam

    def __len__(self) -> int:
        return len(self.H)


def load_validation(inputs_path: Path, stage: StageRange) -> ValidationSet:
    """The validation split of ``inputs.zarr`` with ``stage``'s fixed perturbations (empty without a split)."""
    inputs = NetworkInputs(inputs_path)
    rows = inputs.rows("val")
    if len(rows) == 0:
        return ValidationSet(torch.zeros(0), torch.zeros(0), np.zeros((0, 4, 4)))
    return ValidationSet(inputs.rgb(rows), inputs.depth(stage.name, "val"),
                         inputs.perturbation_matrices(stage.name, "val"))


def _axis_means(errors: dict[str, np.ndarray]) -> dict[str, float]:
    """Mean absolute error per axis name (x, y, z in cm; roll, pitch, yaw in degrees)."""
    out = {axis: float(errors["translation_cm"][:, i].mean()) for i, axis in enumerate(AXES_T)}
    out.update({axis: float(errors["rotation_deg"][:, i].mean()) for i, axis in enumerate(AXES_R)})
    return out


def _metric_key(axis: str) -> str:
    """The ``metrics.jsonl`` key of an axis's validation error: ``val_x_cm`` ... ``val_yaw_deg``."""
    return f"val_{axis}_{'cm' if axis in AXES_T else 'deg'}"


def validation_errors(model: LCCNet, validation: ValidationSet, batch_size: int) -> dict[str, float]:
    """Mean absolute per-axis errors on the stage's fixed validation perturbations (precomputed depth images)."""
    if len(validation) == 0:
        return {}
    errors = residual_errors(  # corrections moves each batch to the model's device
        np.einsum("nij,njk->nik", corrections(model, validation.rgb, validation.depth, batch_size), validation.H))
    model.train()
    out = {_metric_key(axis): value for axis, value in _axis_means(errors).items()}
    out["val_mean_translation_cm"] = float(errors["translation_cm"].mean())
    out["val_mean_rotation_deg"] = float(errors["rotation_deg"].mean())
    return out


def validation_baseline(validation: ValidationSet) -> dict[str, float]:
    """The no-correction error of the stage's fixed validation perturbations (their mean absolute value) per axis
    name (x, y, z in cm; roll, pitch, yaw in degrees); ``{}`` without a validation split."""
    return _axis_means(residual_errors(validation.H)) if len(validation) else {}


def validation_summary(history: list[dict], baseline: dict[str, float]) -> dict:
    """What ``model.pt`` records of the final model's validation: ``{"error": {axis: value}, "baseline": {axis:
    value}}`` with axes ``x, y, z`` (cm) and ``roll, pitch, yaw`` (degrees), ``error`` from the last epoch and
    ``baseline`` the no-correction error of the same perturbations (:func:`validation_baseline`); ``{}`` without a
    validation split."""
    if not baseline or not history:
        return {}
    last = history[-1]
    return {"error": {axis: last[_metric_key(axis)] for axis in baseline if _metric_key(axis) in last},
            "baseline": {axis: round(value, 4) for axis, value in baseline.items()}}


def _epoch_generator(seed: int, epoch: int, ctx: distributed.Context, shared: torch.Generator) -> torch.Generator:
    """The generator of an epoch's perturbations and colour jitter: the shared one when training alone (as before
    torchrun support: one stream for everything), else one per (seed, epoch, rank), so ranks draw different
    perturbations and a resumed epoch draws the same ones."""
    if not ctx.enabled:
        return shared
    return torch.Generator().manual_seed(int(np.random.SeedSequence([seed, epoch, ctx.rank]).generate_state(1)[0]))


def train_stage(out_dir: Path, inputs_path: Path, store_path: Path, stage: StageRange, config: Config,
                init_weights: Path | None, stage_key: str, device: torch.device, log=print) -> dict:
    """Train (or resume training) one stage into ``out_dir``; returns the final validation figures.

    Under ``torchrun`` every rank calls this with the same ``out_dir`` (:mod:`pipeline.learn.distributed`): the network
    is wrapped in DistributedDataParallel, each rank trains on its own block of every step's pairs, and rank 0 alone
    validates and writes. With ``train.mixed_precision`` on CUDA the forward pass and the losses run under bfloat16
    autocast (no gradient scaling is needed for bfloat16)."""
    ctx = distributed.context(cuda=device.type == "cuda")
    if ctx.enabled and device.type == "cuda":
        device = torch.device("cuda", ctx.local_rank)
    torch.manual_seed(config.train.seed)
    if config.train.threads:
        torch.set_num_threads(config.train.threads)
    train = load_frames(inputs_path, store_path, "train")
    if len(train) == 0:
        raise ValueError("the train split is empty")
    model = LCCNet.from_config(config).set_output_range(stage.max_translation_m, stage.max_rotation_deg).to(device)
    if device.type == "cpu":  # oneDNN's own layout for convolutions: the demo's epochs 1.2x faster (docs/results.md)
        model = model.to(memory_format=torch.channels_last)
    step_network = StepNetwork(model, config.scl.feature_layer, config.scl.projection_dim if config.scl.enabled else 0)
    step_size = (config.train.scl_batch_size * config.train.scl_groups if config.scl.enabled
                 else config.train.batch_size)
    step_size = min(step_size, max(1, len(train) // ctx.world_size))
    steps = distributed.steps_per_epoch(len(train), step_size, ctx)
    optimizer = make_optimizer(step_network.parameters(), config)
    scheduler, per_step = make_scheduler(optimizer, stage, config, steps)
    generator = torch.Generator().manual_seed(config.train.seed)
    start_epoch = 0
    history: list[dict] = []
    checkpoint_path = out_dir / CHECKPOINT
    if checkpoint_path.is_file():
        state = read_torch_file(checkpoint_path, what="training checkpoint")
        model.load_state_dict(state["model"])
        if step_network.projection is not None:
            step_network.projection.load_state_dict(state["projection"])
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        generator.set_state(state["generator"].cpu())
        history = state["history"]
        start_epoch = state["epoch"] + 1
        log(f"resuming at epoch {start_epoch + 1} of {stage.epochs} from {checkpoint_path}")
    elif init_weights is not None:
        model.load_state_dict(read_torch_file(init_weights)["model"])
        log(f"initialised from {init_weights}")
    network: torch.nn.Module = step_network
    if ctx.enabled:
        network = DistributedDataParallel(network, device_ids=[device.index] if device.type == "cuda" else None)
    autocast = config.train.mixed_precision and device.type == "cuda"
    validation = load_validation(inputs_path, stage) if ctx.is_writer else None
    baseline = validation_baseline(validation) if validation is not None else {}
    baseline_keys = {_metric_key(axis): value for axis, value in baseline.items()}
    scalars = open_scalar_log(out_dir) if config.train.tensorboard and ctx.is_writer else None
    drawn_at = -math.inf  # when curves.png was last drawn
    for epoch in range(start_epoch, stage.epochs):
        model.train()
        lr = optimizer.param_groups[0]["lr"]  # this epoch's (the scheduler steps after it)
        order = torch.randperm(len(train), generator=generator).numpy()
        sampling = _epoch_generator(config.train.seed, epoch, ctx, generator)
        totals: dict[str, float] = {}
        bar = progress_bar(steps, desc=f"{stage.name} epoch {epoch + 1}/{stage.epochs}", disable=not ctx.is_writer)
        t0, samples = time.perf_counter(), 0
        batches = [distributed.shard(order, s, step_size, ctx) for s in range(steps)]
        steps_inputs = prepared_steps(
            batches, lambda items: prepare_step(train, items, stage, config, sampling, device),
            config.train.overlap_rendering)
        for s, (items, inputs) in enumerate(steps_inputs):
            with torch.autocast("cuda", dtype=torch.bfloat16, enabled=autocast):
                loss, logs = training_step(network, train, items, stage, config, sampling, device,
                                           probe_gradients=s == 0, inputs=inputs)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            samples += inputs.depth.shape[0]
            if per_step:
                scheduler.step()
            for k, v in logs.items():  # the gradient probe runs on an epoch's first step: kept as it is
                totals[k] = v if k.startswith("scl_gradient_ratio") else totals.get(k, 0.0) + v / steps
            bar.set_postfix(loss=f"{logs['loss']:.3f}")
            bar.update(1)
        bar.close()
        seconds = time.perf_counter() - t0
        if not per_step:
            scheduler.step()
        totals = {k: distributed.average(v, ctx) for k, v in totals.items()}
        samples = round(distributed.average(float(samples), ctx) * ctx.world_size)  # network inputs, every process
        if not ctx.is_writer:
            continue
        record = {
            "epoch": epoch + 1,
            "lr": lr,
            "seconds": round(seconds, 2),
            "samples": samples,
            "samples_per_s": round(samples / seconds, 1),
            **{k: round(v, 6) for k, v in totals.items()},
            **{
                k: round(v, 4)
                for k, v in validation_errors(model, validation, config.evaluate.batch_size).items()
            },
        }
        history.append(record)
        save_torch_atomic(
            {
                "model": model.state_dict(),
                **({"projection": step_network.projection.state_dict()} if step_network.projection else {}),
                "optimizer": optimizer.state_dict(),
                "scheduler": scheduler.state_dict(),
                "generator": generator.get_state(),
                "epoch": epoch,
                "history": history,
            },
            checkpoint_path,
        )
        write_text_atomic(
            out_dir / METRICS, "".join(json.dumps(record) + "\n" for record in history)
        )  # rewritten from the checkpoint's history: never ahead of it
        if epoch + 1 == stage.epochs or time.perf_counter() - drawn_at >= CURVES_EVERY_S:
            plot_curves(history, baseline_keys, out_dir / CURVES, title=f"train.{stage.name}")
            drawn_at = time.perf_counter()
        if scalars is not None:
            log_epoch(scalars, record, baseline_keys)
        log(f"{stage.name}: epoch {epoch + 1}/{stage.epochs} loss {record['loss']:.4f}")
    if scalars is not None:
        scalars.close()
    if not ctx.is_writer:
        return {}
    save_torch_atomic(model_contents(model, stage, stage_key, config, validation_summary(history, baseline)),
                      out_dir / MODEL_FILE)
    return {"epochs": stage.epochs, "train_frames": len(train), "processes": ctx.world_size}
