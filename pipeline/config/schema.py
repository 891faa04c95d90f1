"""The typed, frozen configuration: its sections, fields and constraints, and plain data -> typed tree.

A configuration is a tree of frozen dataclasses (one per YAML section). Every field has a type, a default
(the defaults *are* the paper's RELLIS-3D 32-beam setup, mirrored in ``configs/default.yaml``) and one line of
help in its metadata (``config show --doc`` prints it) saying what it means and in which unit. Conversion is strict:

- unknown keys, wrong types and out-of-range values raise :class:`~pipeline.errors.ConfigError` with the
  full key path and what was expected, e.g. ``train.lr: expected a positive float, got "fast"``;
- a YAML file may give only some keys; the others keep their defaults;
- ``--set key.path=value`` overrides any field (list items by index: ``stages.0.epochs=3``); the value is
  parsed as YAML, so ``--set train.lr=1e-4`` and ``--set dataset.sequences=[00000,00001]`` work.

Units follow the code's conventions (metres, radians inside the code); where a field is in another unit
(degrees, milliseconds, centimetres) the unit is in its name.
"""

from __future__ import annotations

import dataclasses
import datetime
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Literal, Union

from pipeline.core.user_yaml import preview, shorten
from pipeline.errors import ConfigError
from pipeline.io.rellis_files import RELLIS_DISTORTION

# --------------------------------------------------------------------------------------------------
# Field constraints: each knows how to check a value and how to describe what it expects.


@dataclass(frozen=True)
class Range:
    """Numeric bound: ``low <= value <= high`` (``low_open``/``high_open`` make the bound strict)."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    def ok(self, value: float) -> bool:
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        if self.high is not None and (value >= self.high if self.high_open else value > self.high):
            return False
        return True

    def describe(self, kind: str) -> str:
        if self.low == 0 and self.low_open and self.high is None:
            return f"a positive {kind}"
        if self.low == 0 and not self.low_open and self.high is None:
            return f"a non-negative {kind}"
        lo = "" if self.low is None else f"{_bound(self.low)} {'<' if self.low_open else '<='} "
        hi = "" if self.high is None else f" {'<' if self.high_open else '<='} {_bound(self.high)}"
        return f"{'an' if kind[0] in 'aeiou' else 'a'} {kind} with {lo}value{hi}"


def _bound(value: float) -> str:
    """A bound as a message shows it: whole numbers in full (65536, 10000000), others as ``:g`` (0.5)."""
    return str(int(value)) if float(value).is_integer() else f"{value:g}"


@dataclass(frozen=True)
class Distinct:
    """A list with at least one item and no item twice."""

    def ok(self, value: tuple) -> bool:
        return len(value) > 0 and len(set(value)) == len(value)

    def describe(self, kind: str) -> str:
        return f"a non-empty list, no item twice, each {kind}"


POSITIVE = Range(low=0, low_open=True)
NON_NEGATIVE = Range(low=0)
FRACTION = Range(low=0, high=1)

# Upper bounds of the integers: every int field has one, so that a typo (1e32, an extra zero or five) is refused with
# the config instead of allocating, looping or overflowing in a stage.
MAX_COUNT = 10**7  # frames, drives, sequences, epochs, steps, evaluations
MAX_POINTS = 10**9  # LiDAR points (a threshold above any scan's count leaves every frame out)
MAX_BATCH = 65_536  # samples per step or forward pass
MAX_SIDE = 8_192  # pixels of an image side
MAX_SEED = 2**32 - 1  # numpy's legacy seeds and most tools' take 32 bits
MAX_THREADS = 1_024  # threads or worker processes on one machine
COUNT = Range(1, MAX_COUNT)
COUNT_OR_ZERO = Range(0, MAX_COUNT)
BATCH = Range(1, MAX_BATCH)
SIDE = Range(1, MAX_SIDE)
SEED = Range(0, MAX_SEED)
THREADS_OR_ZERO = Range(0, MAX_THREADS)
POINTS = Range(0, MAX_POINTS)


def _field(default: Any, check: Range | Distinct | None = None, *, help: str, unkeyed_at_default: bool = False) -> Any:
    """A config field: its default, an optional constraint, and the one line of help ``config show --doc`` prints.
    ``unkeyed_at_default``: an option added after caches existed, left out of a stage's cache key while it holds its
    default (:func:`keyed_plain`), so that entries made before it stay valid."""
    if isinstance(default, (list, dict)):
        raise TypeError("use tuples for sequence defaults (configs are frozen)")
    return field(default=default, metadata={"check": check, "help": help, "unkeyed_at_default": unkeyed_at_default})


def _section(cls: type, help: str) -> Any:
    """A config section (a nested dataclass, defaults and all) with its help."""
    return field(default_factory=cls, metadata={"help": help})


# --------------------------------------------------------------------------------------------------
# Sections


@dataclass(frozen=True)
class SynthConfig:
    seed: int = _field(0, SEED, help="RNG seed of the synthetic world; the same seed writes the same bytes")
    sequences: int = _field(3, Range(1, 99999), help="sequences written as Rellis-3D/00000, 00001, ...")
    frames: int = _field(200, COUNT, help="camera frames per sequence")
    drives: int = _field(2, COUNT_OR_ZERO, help="MCAP drives written to drives/drive_NN.mcap")
    drive_frames: int = _field(40, COUNT, help="LiDAR scans per drive")
    lidar: Literal["os1", "vel", "both"] = _field("both", help="which LiDAR(s) the dataset holds")
    width: int = _field(1920, SIDE, help="rendered image width, pixels (intrinsics scale from RELLIS-3D's 1920)")
    height: int = _field(1200, SIDE, help="rendered image height, pixels (from RELLIS-3D's 1200)")
    drive_lidar_layout: Literal["velodyne", "ouster"] = _field("velodyne", help="PointCloud2 field layout in drives")
    drive_image: Literal["jpeg", "bgr8"] = _field("jpeg", help="CompressedImage (jpeg) or raw Image (bgr8) in drives")
    drive_miscalibration_deg: float = _field(3.0, NON_NEGATIVE, help="per-axis max angle of the initial-guess error")
    drive_miscalibration_m: float = _field(0.15, NON_NEGATIVE, help="per-axis max offset of the initial-guess error")
    drive_frame_spacing_m: float | None = _field(None, POSITIVE,
        unkeyed_at_default=True,
        help="metres the vehicle drives between recorded scans (a throttled recording of distinct views); null = "
             "every scan of a 3 m/s drive, 0.3 m apart")
    drive_sensor_timing: Literal["shared", "own"] = _field("shared",
        unkeyed_at_default=True,
        help="shared: scan and image rendered at one pose; own: each at the vehicle pose of its own stamp, so the "
             "camera-minus-LiDAR time offset moves the image as on a moving vehicle")
    time_offset_ms: float = _field(12.0, help="mean camera-minus-LiDAR header stamp offset in drives, ms")
    time_jitter_ms: float = _field(3.0, NON_NEGATIVE, help="std of the stamp offset's jitter, ms")
    recorder_delay_ms: float = _field(25.0, NON_NEGATIVE, help="mean log_time minus header.stamp, ms")
    near_objects: float = _field(0.0, NON_NEGATIVE,
        unkeyed_at_default=True,
        help="bushes, trees, rocks and poles per 100 m of path just beside the road (reaching to 0-1.5 m from its "
             "edge), seen at 3-15 m by the forward camera; 0 = none")
    compact_sequences: bool = _field(False,
        unkeyed_at_default=True,
        help="a sequence costs what it renders (for many short ones): its scene spans the road it drives plus 80 m "
             "ahead, and the LiDAR leads the camera by 1-2 scans (false: 3-9, and 60 m margins)")
    split: Literal["frames", "sequences"] = _field("frames",
        unkeyed_at_default=True,
        help="pt_*.lst: frames = contiguous 70/15/15 blocks of each sequence; sequences = whole sequences to "
             "train/val/test (15 % each to val and test, at least one), so test scenes are never trained on")

    def __post_init__(self) -> None:
        if self.split == "sequences" and self.sequences < 3:
            raise ConfigError(f"synth.split: sequences needs synth.sequences >= 3 (one each for train, val and "
                              f"test), got {self.sequences}")


@dataclass(frozen=True)
class DatasetConfig:
    kind: Literal["rellis3d", "kitti_odometry", "mcap"] = _field("rellis3d",
        help="on-disk layout of the source dataset: RELLIS-3D, KITTI odometry, or a folder of logged MCAP drives")
    root: str | None = _field(None, help="dataset root folder; null = the synthetic world of this config")
    trusted: str | None = _field(None,
        unkeyed_at_default=True,
        help="kind mcap: the drives' trusted extrinsic, one file for all or a folder of VEHICLE.yaml/.json files (an "
             "--initial file or an accepted report.json); the vehicle id as calibrate.fleet reads it")
    lidar: Literal["vel", "os1"] = _field("vel",
        help="RELLIS-3D LiDAR: vel (Ultra Puck, 32 beams, the paper's) or os1 (64)")
    lidar_topic: str | None = _field(None,
        unkeyed_at_default=True, help="kind mcap: the drives' PointCloud2 topic; null = the single one each drive has")
    image_topic: str | None = _field(None, unkeyed_at_default=True,
                                     help="kind mcap: the camera image topic; null = the single one")
    camera_info_topic: str | None = _field(None, unkeyed_at_default=True,
                                           help="kind mcap: the CameraInfo topic; null = the single one")
    sequences: tuple[str, ...] = _field((), help="sequences to ingest; empty = all found")
    distortion: tuple[float, float, float, float, float] = _field(RELLIS_DISTORTION,
        help="plumb_bob k1 k2 p1 p2 k3; RELLIS-3D does not ship it, this is its published value")
    pair_tolerance_ms: float = _field(50.0, POSITIVE, help="max |image stamp - scan stamp| for a pair, ms")


@dataclass(frozen=True)
class IngestConfig:
    jobs: int = _field(2, Range(1, MAX_THREADS), help="joblib worker processes writing frames")
    on_error: Literal["fail", "skip"] = _field("fail", help="a bad frame stops the ingest, or is skipped and listed")
    split_seed: int = _field(0, SEED, help="seed of the by-sequence split used when split lists are missing")


@dataclass(frozen=True)
class PrecomputeConfig:
    input_height: int = _field(256, SIDE, help="network input height, pixels (LCCNet: 256)")
    input_width: int = _field(512, SIDE, help="network input width, pixels (LCCNet: 512)")
    interpolation: Literal["none", "maxpool", "avgpool", "linear", "nearest"] = _field("maxpool",
        help="native-resolution depth -> input size; none: projected at the input size, linear: LCCNet's bilinear "
             "resize")
    subsample_rate: Literal[1, 2, 4, 8] = _field(1, help="keep every k-th point (or beam) of each scan")
    subsample_mode: Literal["point", "ring"] = _field("point", help="uniform point subsampling or every k-th beam")
    max_depth_m: float = _field(80.0, POSITIVE, help="depth normalisation: value = z / max_depth_m (LCCNet: 80)")
    depth_encoding: Literal["linear", "near"] = _field("linear",
        unkeyed_at_default=True,
        help="network depth value, set per point before the interpolation; empty pixels 0: linear = z / max_depth_m "
             "(LCCNet), near = 1 - z / max_depth_m clipped to [0, 1] (max-pooling keeps the nearest point)")
    cull_margin_deg: float = _field(5.0, NON_NEGATIVE,
        help="extra cone angle kept around the view (see pipeline/data/precompute.py)")
    eval_seed: int = _field(1, SEED, help="seed of the fixed validation/test perturbations")


@dataclass(frozen=True)
class StageRange:
    name: str = _field("150cm_20deg", help="stage name, used in cache folders, model files and tables")
    max_translation_m: float = _field(1.5, POSITIVE, help="per-axis offset range: U(-max, max), metres")
    max_rotation_deg: float = _field(20.0, POSITIVE, help="per-axis angle range: U(-max, max), degrees")
    epochs: int = _field(120, COUNT, help="training epochs of this stage")
    translation_axes: tuple[Literal["x", "y", "z"], ...] = _field(("x", "y", "z"), Distinct(),
        help="camera axes whose offsets are sampled (training and the fixed perturbations); the others stay 0")
    lr_milestones: tuple[int, ...] | None = _field(None, COUNT_OR_ZERO,
        help="this range's epochs at which the LR decays; null = train's")
    lr_gamma: float | None = _field(None, Range(0, 1, low_open=True), help="this range's decay factor; null = train's")
    scl_weight: float | None = _field(None, NON_NEGATIVE,
        unkeyed_at_default=True, help="this range's factor on scl.weight_rotation and scl.weight_translation; null = 1")
    scl_temperature: float | None = _field(None, POSITIVE, unkeyed_at_default=True,
                                           help="this range's SupCon temperature; null = scl's")


@dataclass(frozen=True)
class PretrainPhase:
    name: str = _field("offsets_pretrain", help="stage name (train.<name>); must differ from every range's")
    max_translation_m: float = _field(1.5, POSITIVE, help="per-axis offset range: U(-max, max), metres; no rotation")
    epochs: int = _field(60, COUNT, help="training epochs of this phase")
    translation_axes: tuple[Literal["x", "y", "z"], ...] = _field(("x", "y", "z"), Distinct(),
        help="camera axes offset in this phase; the others stay 0 (['x', 'z']: the height, which else blocks z, left "
             "out)")


PAPER_STAGES = (
    StageRange("150cm_20deg", 1.5, 20.0, 120),
    StageRange("100cm_10deg", 1.0, 10.0, 50),
    StageRange("50cm_5deg", 0.5, 5.0, 50),
    StageRange("20cm_2deg", 0.2, 2.0, 50),
    StageRange("10cm_1deg", 0.1, 1.0, 50),
)


@dataclass(frozen=True)
class ModelConfig:
    width_multiplier: float = _field(1.0, POSITIVE, help="scales every encoder/decoder channel count (1.0 = LCCNet)")
    max_displacement: int = _field(4, Range(1, 8), help="correlation search radius; (2d+1)^2 channels (LCCNet: 4)")
    feature_stride: Literal[8, 16, 32] = _field(32,
        help="correlate layer4 (stride 32, LCCNet), layer3 (16, for small inputs) or layer2 (8: finer image shifts)")
    decoder_context: Literal["none", "lidar", "both"] = _field("none",
        help="encoder feature maps concatenated to the correlation at the decoder input (PWC-Net style); none = LCCNet")
    rgb_weights: str | None = _field(None,
        help="local file with torchvision resnet18 ImageNet weights; null = random init")
    dropout: float = _field(0.0, FRACTION, help="dropout before the fully connected head (LCCNet: 0.0)")
    head: Literal["lccnet", "identity"] = _field("lccnet",
        unkeyed_at_default=True,
        help="output layers: lccnet = raw metres and quaternion; identity = scaled to the range, starting at no "
             "correction")


@dataclass(frozen=True)
class SclConfig:
    enabled: bool = _field(True, help="add the supervised contrastive losses with the b^3 batch composition")
    temperature: float = _field(0.07, POSITIVE, help="SupCon temperature (Khosla et al.: 0.07)")
    weight_rotation: float = _field(0.1, NON_NEGATIVE, help="lambda_rot on the rotation-feature SCL term")
    weight_translation: float = _field(0.1, NON_NEGATIVE, help="lambda_trans on the translation-feature SCL term")
    feature_layer: Literal["branch", "fc1"] = _field("branch",
        help="features: rotation/translation branch embeddings or fc1")
    projection_dim: int = _field(0, Range(0, MAX_SIDE),
        unkeyed_at_default=True,
        help="SCL on a 2-layer projection of the features to this size (SupCon's practice); 0 = on the features")


@dataclass(frozen=True)
class TrainConfig:
    batch_size: int = _field(120, BATCH, help="samples per step before b^3 composition (paper: 120)")
    scl_batch_size: int = _field(4, Range(1, 40),
        help="b of the b^3 composition (b^3 samples per SCL step, at most 40^3 = 64000; b^2 in a phase)")
    scl_groups: int = _field(1, Range(1, MAX_THREADS),
        unkeyed_at_default=True,
        help="b^3 compositions stacked in one SCL step, each with its own pairs and draws (paper: 1)")
    lr: float = _field(3e-4, POSITIVE, help="Adam learning rate (LCCNet: 3e-4)")
    weight_decay: float = _field(5e-6, NON_NEGATIVE, help="Adam weight decay (LCCNet: 5e-6)")
    lr_milestones: tuple[int, ...] = _field((20, 50, 70), COUNT_OR_ZERO,
        help="epochs at which the LR is multiplied by lr_gamma")
    lr_gamma: float = _field(0.5, Range(0, 1, low_open=True), help="LR decay factor at each milestone")
    optimizer: Literal["adam", "adamw"] = _field("adam", unkeyed_at_default=True,
                                                 help="adam (LCCNet) or adamw (decoupled weight decay)")
    schedule: Literal["milestones", "cosine"] = _field("milestones",
        unkeyed_at_default=True,
        help="milestones: lr_milestones/lr_gamma per epoch (LCCNet); cosine: per step, after warmup_steps, to 0")
    warmup_steps: int = _field(0, COUNT_OR_ZERO, unkeyed_at_default=True,
                               help="linear warm-up steps of the cosine schedule")
    loss: Literal["lccnet", "range"] = _field("lccnet",
        unkeyed_at_default=True,
        help="lccnet: SmoothL1 metres, radians, metres; range: L1 offsets, angle and cloud term in units of the range")
    weight_translation: float = _field(2.0, NON_NEGATIVE, help="lambda_t of the pose loss (LCCNet: 2.0)")
    weight_rotation: float = _field(1.0, NON_NEGATIVE, help="lambda_r of the pose loss (LCCNet: 1.0)")
    weight_point_cloud: float = _field(0.5, FRACTION, help="w_pc: total = (1-w)*pose + w*cloud distance (LCCNet: 0.5)")
    color_jitter: float = _field(0.1, NON_NEGATIVE, help="brightness/contrast/saturation jitter (LCCNet: 0.1)")
    init_from_previous: bool = _field(True, help="initialise each stage from the previous (wider) stage's weights")
    init_weights: str | None = _field(None,
        help="a calibpipe model.pt the first range starts from (fine-tuning); null = fresh")
    pretrain: tuple[PretrainPhase, ...] = _field((),
        help="offsets-only networks trained in order before the first range, each from the one before; () = none")
    seed: int = _field(0, SEED, help="seed of weights, sampling and perturbations")
    overlap_rendering: bool = _field(False,
        help="render the next step's depth images on a worker thread during this step's pass (same draws)")
    threads: int = _field(0, THREADS_OR_ZERO,
        help="torch CPU threads (0 = torch's default); 1 is robust on a shared machine")
    device: Literal["auto", "cpu", "cuda"] = _field("auto", help="auto = CUDA when available")
    mixed_precision: bool = _field(False, help="autocast to bfloat16/float16 on CUDA")
    tensorboard: bool = _field(False,
        unkeyed_at_default=True,
        help="also log each epoch's scalars to <train entry>/tensorboard/ (pip install 'calibpipe[tensorboard]')")

    def __post_init__(self) -> None:
        if self.warmup_steps and self.schedule != "cosine":
            raise ConfigError(f"train.warmup_steps: {self.warmup_steps} needs train.schedule: cosine "
                              "(milestones has no warm-up)")


@dataclass(frozen=True)
class EvaluateConfig:
    batch_size: int = _field(16, BATCH, help="frames per forward pass")
    min_points: int = _field(10, POINTS,
        help="leave out test frames whose perturbed cloud puts fewer points into the image (LCCNet: 10)")


@dataclass(frozen=True)
class RefineConfig:
    enabled: bool = _field(True, help="refine the chain's estimate on the drive's own edges at full resolution")
    objective: Literal["silhouette"] = _field("silhouette",
        unkeyed_at_default=True,
        help="what the refinement maximises and its verdict scores: silhouette (LiDAR silhouettes on image edges)")
    silhouettes: Literal["sides", "tops", "both"] = _field("both",
        help="LiDAR depth edges the refinement aligns: sides (vertical silhouettes), tops (object tops, skyline), both")
    axis_verdict: Literal["reselected", "paired"] = _field("reselected", unkeyed_at_default=True,
        help="how each axis's held-out test scores a fold's result against it with that axis at the guess: "
             "reselected (the verdict score, silhouettes found again under each) or paired (both on the search's "
             "silhouettes found at the fold's result, 4 fall-offs inside the image)")
    rounds: int = _field(1, Range(1, 6), unkeyed_at_default=True,
        help="searches at most: each further one without the axes the verdict held in the one before, its folds "
             "too (1: the axes held by the verdict go back to the guess in the one search's results)")
    max_translation_cm: float = _field(20.0, NON_NEGATIVE,
        help="the refinement moves each offset at most this far from where it starts, cm")
    max_rotation_deg: float = _field(3.0, NON_NEGATIVE,
        help="the refinement turns each angle at most this far from where it starts, degrees")
    levels: tuple[float, ...] = _field((4.0, 2.0, 1.0), Distinct(),
        help="edge fall-offs of the search's levels, coarse to fine, in multiples of the gate's (width / 160 px)")
    halvings: int = _field(2, Range(0, 10), help="step halvings per level (steps start at the level's fall-off)")
    offset_levels: int = _field(0, Range(0, 100),
        help="the finest levels that search the offsets too (0: the refinement turns only; the offsets keep the "
             "initial guess)")
    newton_steps: int = _field(0, Range(0, 20), unkeyed_at_default=True,
        help="Newton steps on the smooth objective after the finest level's compass search (0: none)")
    border_margin: float = _field(0.0, Range(0.0, 20.0), unkeyed_at_default=True,
        help="each level keeps only the silhouettes found at least this many of its fall-offs inside the image (0: "
             "all in view); one that leaves the image scores 0, which holds a search near its start")
    max_evaluations: int = _field(2000, COUNT, help="objective evaluations per search at most")

    def __post_init__(self) -> None:
        if not all(level > 0 for level in self.levels):
            raise ConfigError(f"calibrate.refine.levels: expected positive fall-off multiples, got {list(self.levels)}")


@dataclass(frozen=True)
class ViewsConfig:
    min_travel_m: float = _field(5.0, POSITIVE,
        help="a view is distinct when this many metres of travel (by scan registration) from every other view, or ...")
    min_turn_deg: float = _field(10.0, POSITIVE, help="... this many degrees of turn")
    min_overlap: float = _field(0.6, FRACTION,
        help="a registered motion between two frames is trusted when this share of the later scan's structure points "
             "has a partner in the earlier scan under it (consecutive 10 Hz KITTI scans: 0.96; different streets: "
             "< 0.35); untrusted: the frames are in different places")
    max_speed_mps: float = _field(70.0, POSITIVE,
        help="... and when it implies no faster travel than this over the time between the scans, m/s")


@dataclass(frozen=True)
class FleetConfig:
    vehicle_from: Literal["folder", "topic", "metadata"] = _field("folder",
        help="where a drive's vehicle id comes from: its folder's name, its LiDAR topic's first component, or its MCAP "
             "metadata (calibrate.fleet.metadata_key)")
    metadata_key: str = _field("vehicle", help="the MCAP metadata key holding the vehicle id (vehicle_from: metadata)")
    drift_sigmas: float = _field(3.0, POSITIVE,
        help="a vehicle's result is flagged as drift when it moves more than this many combined standard deviations "
             "(its own and its recent results') from its recent results on some axis")


@dataclass(frozen=True)
class CalibrateConfig:
    pair_tolerance_ms: float = _field(25.0, POSITIVE, help="max |image stamp - scan stamp| of a scan-image pair, ms")
    max_frames: int = _field(100, COUNT, help="pairs used per drive at most, taken evenly over the drive")
    min_frames: int = _field(5, COUNT, help="a drive with fewer usable pairs is an error")
    min_points_in_view: int = _field(200, POINTS,
        help="skip pairs with fewer LiDAR points in the image (initial guess)")
    batch_size: int = _field(16, BATCH, help="frames per forward pass of the chain")
    outlier_sigmas: float = _field(3.0, POSITIVE,
        help="per-frame estimates farther than this many robust sigmas are outliers")
    min_score_gain: float = _field(0.0, NON_NEGATIVE,
        help="a refinement must raise the mean edge score by more than this")
    min_score_t: float = _field(3.0, NON_NEGATIVE,
        help="... with a paired t-statistic over the frames of at least this")
    min_axis_gain: float = _field(0.1, FRACTION,
        help="a model moves an axis only if its validation error there is this fraction below no correction")
    hold_unobserved: bool = _field(False,
        help="with refine off: measure which axes the drive constrains (73 scorings) and keep the initial guess on "
             "the others (max_axis_std_*); the refinement always does")
    max_axis_std_cm: float = _field(5.0, POSITIVE,
        help="an offset whose standard deviation from the drive's score curvature exceeds this keeps the initial "
             "guess, cm")
    max_axis_std_deg: float = _field(0.5, POSITIVE,
        help="an angle whose standard deviation from the drive's score curvature exceeds this keeps the initial "
             "guess, degrees")
    held_offset_std_cm: float = _field(5.0, NON_NEGATIVE,
        help="the error assumed of each offset the refinement keeps at the initial guess (std, cm): it shifts the "
             "turns the drive prefers, which the turns' reported uncertainty includes")
    refine: RefineConfig = _section(RefineConfig, "refinement on the drive itself after the chain")
    views: ViewsConfig = _section(ViewsConfig, "a drive's distinct views, from its motion (the verdict's units)")
    fleet: FleetConfig = _section(FleetConfig, "a batch per vehicle: vehicle ids and the drift flag (summary.json)")
    start_stage: str | None = _field(None,
        help="range whose model starts the chain (wider ones left out); null = the widest")
    jobs: int = _field(1, Range(1, 10_000), help="drives calibrated in parallel (--jobs)")
    backend: Literal["loky", "threading", "dask", "ray"] = _field("loky",
        help="where the batch's drives run: loky processes here, threads, a dask.distributed or a Ray cluster "
             "(docs/scaling.md)")
    scheduler: str | None = _field(None,
        help="cluster address of calibrate.backend dask (tcp://host:port) or ray (ray://host:10001, auto); null = a "
             "local cluster of calibrate.jobs worker processes")
    threads: int = _field(0, THREADS_OR_ZERO, help="torch CPU threads per drive (0 = torch's default)")
    device: Literal["auto", "cpu", "cuda"] = _field("auto", help="where the chain runs; auto = CUDA when available")


@dataclass(frozen=True)
class Config:
    synth: SynthConfig = _section(SynthConfig, "the synthetic RELLIS-3D world")
    dataset: DatasetConfig = _section(DatasetConfig, "which dataset, where, which LiDAR")
    ingest: IngestConfig = _section(IngestConfig, "writing the Zarr store")
    precompute: PrecomputeConfig = _section(PrecomputeConfig, "network inputs and subsamples")
    stages: tuple[StageRange, ...] = _field(PAPER_STAGES, help="miscalibration ranges, widest first (chained in order)")
    model: ModelConfig = _section(ModelConfig, "LCCNet backbone")
    scl: SclConfig = _section(SclConfig, "supervised contrastive learning")
    train: TrainConfig = _section(TrainConfig, "optimisation")
    evaluate: EvaluateConfig = _section(EvaluateConfig, "metrics and tables")
    calibrate: CalibrateConfig = _section(CalibrateConfig, "batch calibration of logged drives")


# --------------------------------------------------------------------------------------------------
# Conversion of plain data (parsed YAML) into the typed tree, with key paths in every error.


def _got(value: Any) -> str:
    """The value as an error message shows it: a short preview, never the whole of a large value."""
    return preview(value)


PREVIEW_KEY = 200  # characters of an unknown key an error shows


def _fail(path: str, expected: str, value: Any) -> ConfigError:
    return ConfigError(f"{path}: expected {expected}, got {_got(value)}")


def _describe(tp: Any, check: Range | Distinct | None = None) -> str:
    origin = typing.get_origin(tp)
    if tp is bool:
        return "true or false"
    if tp is int:
        return check.describe("integer") if check else "an integer"
    if tp is float:
        return check.describe("float") if check else "a number"
    if tp is str:
        return "a string"
    if origin is Literal:
        return "one of " + ", ".join(_got(c) for c in typing.get_args(tp))
    if origin in (Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return " or ".join(_describe(a, check) for a in args) + " or null"
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            if isinstance(check, Range):
                return f"a list, each item {_describe(args[0], check)}"
            return check.describe(_describe(args[0])) if check else f"a list of {_describe(args[0])}"
        return f"a list of {len(args)} numbers" if all(a is float for a in args) else f"a list of {len(args)} items"
    if dataclasses.is_dataclass(tp):
        return "a mapping"
    return str(tp)


def _convert(tp: Any, value: Any, path: str, check: Range | Distinct | None = None) -> Any:
    origin = typing.get_origin(tp)
    if origin in (Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        if dataclasses.is_dataclass(args[0]) or typing.get_origin(args[0]) is tuple:
            return _convert(args[0], value, path, check)  # errors inside name their own key
        try:
            return _convert(args[0], value, path, check)
        except ConfigError:
            raise _fail(path, _describe(tp, check), value) from None
    if dataclasses.is_dataclass(tp):
        return _from_mapping(tp, value, path)
    if origin is Literal:
        choices = typing.get_args(tp)
        for choice in choices:
            if value == choice and type(value) is type(choice):
                return choice
            if isinstance(choice, str) and not isinstance(value, str) and str(value) == choice:
                return choice  # YAML reads 00000 as an int; accept it for string choices
        raise _fail(path, _describe(tp), value)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise _fail(path, _describe(tp, check), value)
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            items = tuple(_convert_item(args[0], v, f"{path}.{i}", check) for i, v in enumerate(value))
            if isinstance(check, Distinct) and not check.ok(items):
                raise _fail(path, _describe(tp, check), value)
            return items
        if len(value) != len(args):
            raise _fail(path, _describe(tp), value)
        return tuple(_convert(a, v, f"{path}.{i}") for i, (a, v) in enumerate(zip(args, value)))
    if tp is bool:
        if not isinstance(value, bool):
            raise _fail(path, _describe(tp), value)
        return value
    if tp in (int, float):
        number = _as_number(tp, value)
        if number is None or (check is not None and not check.ok(number)):
            raise _fail(path, _describe(tp, check), value)
        return number
    if tp is str:
        if isinstance(value, bool) or not isinstance(value, (str, int, float, datetime.date)):
            raise _fail(path, _describe(tp), value)  # null, a list or mapping, !!binary bytes, a !!set
        return str(value)  # YAML reads a sequence name like 00001 as the int 1 unless quoted; keep digits
    raise TypeError(f"unsupported config type {tp!r} at {path}")


def _convert_item(tp: Any, value: Any, path: str, check: Range | Distinct | None) -> Any:
    """One item of a list field: a :class:`Range` of the list bounds each item; an item that is a mapping in the
    schema (a range, a phase) may not be null (which would silently stand for the defaults)."""
    if value is None and dataclasses.is_dataclass(tp):
        raise _fail(path, "a mapping", value)
    return _convert(tp, value, path, check if isinstance(check, Range) else None)


def _as_number(tp: type, value: Any) -> int | float | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, str):  # YAML 1.1 reads 3e-4 (no dot) as a string; --set values arrive as strings
        try:
            value = float(value) if tp is float else int(value)
        except ValueError:
            return None
    if tp is int:
        return value if isinstance(value, int) else None
    if isinstance(value, (int, float)) and math.isfinite(value):
        return float(value)
    return None


def _from_mapping(cls: type, data: Any, path: str) -> Any:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise _fail(path or "config", "a mapping", data)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(map(str, data)) - set(fields))
    if unknown:
        where = shorten(f"{path}.{unknown[0]}" if path else unknown[0], PREVIEW_KEY)
        raise ConfigError(f"{where}: unknown key (expected one of: {', '.join(fields)})")
    kwargs = {}
    for name, f in fields.items():
        if name in data:
            sub = f"{path}.{name}" if path else name
            kwargs[name] = _convert(hints[name], data[name], sub, f.metadata.get("check"))
    return cls(**kwargs)


# --------------------------------------------------------------------------------------------------
# Public API


def pretraining_ranges(config: Config) -> tuple[StageRange, ...]:
    """The phases of ``train.pretrain`` as ranges without rotation (``max_rotation_deg == 0``, which no chain range
    can have: that is how a pretraining network is told apart). :class:`ConfigError` when a name is taken twice."""
    taken = {s.name for s in config.stages}
    ranges = []
    for i, phase in enumerate(config.train.pretrain):
        if phase.name in taken:
            raise ConfigError(f"train.pretrain.{i}.name: {phase.name!r} is already the name of a range or phase")
        taken.add(phase.name)
        ranges.append(StageRange(phase.name, phase.max_translation_m, 0.0, phase.epochs, phase.translation_axes))
    return tuple(ranges)


def trained_ranges(config: Config) -> tuple[StageRange, ...]:
    """Every range a network is trained on: the chain's ``stages``, then the :func:`pretraining_ranges` (last, so the
    fixed perturbations of the chain's ranges keep their seeds). A pretraining network only initialises what follows
    it; it is not part of the chain."""
    return config.stages + pretraining_ranges(config)


def config_from_dict(data: dict | None) -> Config:
    """Build a validated :class:`Config` from plain data (missing keys keep their defaults)."""
    return _from_mapping(Config, data, "")


def field_choices(section: type, name: str) -> tuple[str, ...]:
    """The values a ``Literal`` field of a config section allows, in the schema's order (the command line builds its
    choice lists from them)."""
    hint = typing.get_type_hints(section)[name]
    values = [v for arg in (typing.get_args(hint) if typing.get_origin(hint) is not Literal else (hint,))
              if typing.get_origin(arg) is Literal for v in typing.get_args(arg)]
    if not values:
        raise TypeError(f"{section.__name__}.{name} is not a Literal field")
    return tuple(values)


def keyed_plain(value: Any) -> Any:
    """A config section (or any part of the config) as a stage's cache key reads it: :func:`to_plain`, less every
    field marked ``unkeyed_at_default`` that holds its default, at any depth (lists of sections included)."""
    if dataclasses.is_dataclass(value):
        return {f.name: keyed_plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if not (f.metadata.get("unkeyed_at_default") and getattr(value, f.name) == f.default)}
    if isinstance(value, (tuple, list)):
        return [keyed_plain(v) for v in value]
    return value


def to_plain(value: Any) -> Any:
    """The config (or any part of it) as plain JSON-able data: dicts, lists, numbers, strings, None."""
    if dataclasses.is_dataclass(value):
        return {f.name: to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (tuple, list)):
        return [to_plain(v) for v in value]
    return value
