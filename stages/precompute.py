"""Stage ``precompute``: the frame store -> network inputs, subsampled clouds and fixed evaluation perturbations.

Reads ``precompute`` and the trained ranges (``stages`` and the offsets pretraining of ``train.pretrain_*``, for
culling and the evaluation perturbations). Upstream: ``ingest``.
Output ``<workdir>/precompute/<key>/inputs.zarr``, for the frames of every split (``M`` frames)::

    frames        (M,) int64            the store frame each row comes from
    rgb           (M, h, w, 3) uint8    RGB resized once to the network input size, one frame per chunk
    points        (Q, 3) float32        ground-truth camera-frame clouds, subsampled and culled (see pipeline/data/precompute.py)
    offsets       (M + 1,) int64        row i's points are points[offsets[i]:offsets[i + 1]]
    splits/{train,val,test}             rows of each split
    eval/<stage>/<split>/perturbation   (n, 6) float64 fixed [tx, ty, tz, rx, ry, rz] (m, rad), p_mis = H @ p_cam
    eval/<stage>/<split>/depth          (n, h, w) float32 network-input depth under that perturbation
    lccnet/<split>_RT_<stage>.csv       the same perturbations in LCCNet's CSV format

The native cameras stay in the ingest store (``sequences/K``, ``sequences/D``, ``image_size``).
"""

from __future__ import annotations


import click
import numpy as np
import zarr
from zarr.codecs import ZstdCodec

from pipeline.data import precompute as pc
from pipeline.data import store
from pipeline.config import Config, to_plain, trained_ranges
from pipeline.data.frames import SPLITS
from pipeline.core.progress import progress
from pipeline.workflow.runner import StageRun, StageSpec

VERSION = 1
INPUTS = "inputs.zarr"


def _run(run: StageRun) -> dict:
    config = run.config
    p = config.precompute
    source = store.open_store(run.upstream["ingest"] / "store.zarr")
    split_rows = {split: source[f"splits/{split}"][:] for split in SPLITS}
    frames = np.unique(np.concatenate(list(split_rows.values()))).astype(np.int64)
    row_of = {int(f): i for i, f in enumerate(frames)}
    out = zarr.open_group(str(run.out_dir / INPUTS), mode="w")
    h, w = p.input_height, p.input_width
    out.create_array("rgb", shape=(len(frames), h, w, 3), chunks=(1, h, w, 3), dtype="uint8", compressors=ZstdCodec(level=3))
    ranges = trained_ranges(config)
    widest_rot = max(np.deg2rad(s.max_rotation_deg) for s in ranges)
    widest_t = max(s.max_translation_m for s in ranges)
    clouds, offsets = [], [0]
    for row, frame in enumerate(progress(frames, total=len(frames), desc="precompute")):
        camera = pc.frame_camera(source, int(frame))
        out["rgb"][row] = pc.resize_rgb(store.frame_image(source, int(frame)), w, h)
        points, ring = store.frame_points(source, int(frame))
        points = points[pc.subsample(points, ring, p.subsample_rate, p.subsample_mode)]
        T = source["sequences/T_cam_lidar"][int(source["sequence"][int(frame)])]
        cloud = pc.camera_frame_cloud(points, T)
        cloud = cloud[pc.cull_mask(cloud, camera, widest_rot, widest_t, p.cull_margin_deg)]
        clouds.append(cloud)
        offsets.append(offsets[-1] + len(cloud))
    store.write_array(out, "frames", frames)
    store.write_array(out, "points", np.concatenate(clouds) if clouds else np.zeros((0, 3), np.float32))
    store.write_array(out, "offsets", np.asarray(offsets, dtype=np.int64))
    splits = out.require_group("splits")
    for split, members in split_rows.items():
        store.write_array(splits, split, np.array([row_of[int(f)] for f in members], dtype=np.int64))
    csv_dir = run.out_dir / "lccnet"
    csv_dir.mkdir(exist_ok=True)
    for stage_index, stage in enumerate(ranges):
        for split_index, split in enumerate(("val", "test")):
            rows = splits[split][:]
            table = pc.fixed_perturbations(len(rows), stage.max_translation_m, stage.max_rotation_deg,
                                           (p.eval_seed, stage_index, split_index), stage.translation_axes)
            group = out.require_group(f"eval/{stage.name}/{split}")
            store.write_array(group, "perturbation", table)
            depth = np.zeros((len(rows), h, w), dtype=np.float32)
            for k, row in enumerate(rows):
                frame = int(frames[row])
                cloud = np.asarray(out["points"][offsets[row] : offsets[row + 1]])
                H = pc.perturbation_matrix(table[k])
                depth[k] = pc.perturbed_depth(cloud, H, pc.frame_camera(source, frame), (h, w), p.interpolation, p.max_depth_m)
            store.write_array(group, "depth", depth)
            pc.write_lccnet_csv(csv_dir / f"{split}_RT_{stage.name}.csv", frames[rows], table)
    out.attrs.update({"input_size": [h, w], "interpolation": p.interpolation, "max_depth_m": p.max_depth_m,
                      "subsample": [p.subsample_rate, p.subsample_mode], "stages": [s.name for s in ranges]})
    return {"frames": int(len(frames)), "points": int(offsets[-1]),
            "splits": {s: int(len(r)) for s, r in split_rows.items()},
            "mean_points_per_frame": round(offsets[-1] / max(1, len(frames)), 1)}


def _stage_ranges(config: Config) -> list[dict]:
    """What the precompute reads of each stage: its name and ranges, in order (the culling cone and the fixed
    perturbations). Not its ``epochs``: a longer training must not invalidate the inputs, and with them every
    trained stage downstream."""
    return [{"name": s.name, "max_translation_m": s.max_translation_m, "max_rotation_deg": s.max_rotation_deg,
             "translation_axes": list(s.translation_axes)} for s in trained_ranges(config)]


def specs(config: Config) -> list[StageSpec]:
    return [
        StageSpec(
            name="precompute",
            folder="precompute",
            version=VERSION,
            config={"precompute": to_plain(config.precompute), "stages": _stage_ranges(config)},
            run=_run,
            upstream=("ingest",),
            description="network inputs, subsampled clouds, fixed evaluation perturbations",
        )
    ]


def register(cli: click.Group) -> None:
    @cli.command("precompute")
    @click.option("--force", is_flag=True, help="Recompute even if cached.")
    @click.option("--dry-run", is_flag=True, help="Print what would run and why; change nothing.")
    @click.pass_obj
    def precompute_command(session, force, dry_run):
        """Precompute network inputs, subsamples and the fixed evaluation perturbations."""
        outputs = session.run(["precompute"], force=force, dry_run=dry_run)
        if outputs:
            click.echo(f"precompute: {outputs['precompute'] / INPUTS}")
