"""``inputs.zarr``: the network inputs the precompute stage writes once from the frame store, and their readers.

Layout, for the ``M`` frames of every split (``<workdir>/precompute/<key>/inputs.zarr``)::

    frames        (M,) int64            the store frame each row comes from
    rgb           (M, h, w, 3) uint8    RGB resized once to the network input size, one frame per chunk
    points        (Q, 3) float32        ground-truth camera-frame clouds, subsampled and culled (precompute.py)
    offsets       (M + 1,) int64        row i's points are points[offsets[i]:offsets[i + 1]]
    splits/{train,val,test}             rows of each split
    eval/<stage>/<split>/perturbation   (n, 6) float64 fixed [tx, ty, tz, rx, ry, rz] (m, rad), p_mis = H @ p_cam
    eval/<stage>/<split>/depth          (n, h, w) float32 network-input depth under that perturbation, encoded as
                                        training encodes it (precompute.depth_encoding, pipeline.core.depth)

Attributes: ``input_size`` ``[h, w]``, ``interpolation``, ``max_depth_m``, ``depth_encoding``, ``subsample``
``[rate, mode]``, ``stages``.
Beside the store, ``lccnet/<split>_RT_<stage>.csv`` holds the same perturbations in LCCNet's CSV format. The native
cameras stay in the ingest store (``sequences/K``, ``sequences/D``, ``image_size``). Evaluation perturbations exist
for the ``val`` and ``test`` splits.

Every array is written with zstd's content checksum (:func:`pipeline.data.store.checked_zstd`), and
:class:`NetworkInputs` reads through :func:`pipeline.data.store.read`: a chunk damaged after it was written is a
one-line error naming its file and ``calibpipe precompute --force`` (inputs of precompute version 1 have no checksums).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import zarr

from pipeline.config import PrecomputeConfig, StageRange
from pipeline.core.progress import progress
from pipeline.data import precompute as pc
from pipeline.data import store
from pipeline.data.frames import SPLITS

INPUTS = "inputs.zarr"
LCCNET = "lccnet"  # beside inputs.zarr: the fixed perturbations as LCCNet's CSV files
EVAL_SPLITS = ("val", "test")  # the splits that get fixed perturbations
STAGE = "precompute"  # the stage that writes inputs.zarr, named by the error on a damaged chunk


def consecutive_runs(rows: np.ndarray) -> list[tuple[int, int]]:
    """``rows`` in order as ``(first, stop)`` runs of consecutive rows: ``[3, 4, 5, 9, 2]`` gives
    ``[(3, 6), (9, 10), (2, 3)]``."""
    rows = np.asarray(rows, dtype=np.int64)
    if rows.size == 0:
        return []
    breaks = np.flatnonzero(np.diff(rows) != 1) + 1
    starts = np.concatenate([[0], breaks])
    stops = np.concatenate([breaks, [rows.size]])
    return [(int(rows[a]), int(rows[b - 1]) + 1) for a, b in zip(starts, stops)]


def _rows_named(first: int, stop: int) -> str:
    return f"row {first}" if stop == first + 1 else f"rows {first}-{stop - 1}"


class NetworkInputs:
    """Read access to an ``inputs.zarr``: rows of a split, their clouds and images, the fixed perturbations."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.group = zarr.open_group(str(path), mode="r")
        self._offsets: np.ndarray | None = None

    def _read(self, name: str, selection=slice(None), what: str | None = None) -> np.ndarray:
        """``group[name][selection]``; CacheCorruptError naming the chunk when one is damaged (module docstring)."""
        return store.read(self.group[name], selection, what, STAGE)

    @property
    def offsets(self) -> np.ndarray:
        """``(M + 1,)`` int64: row ``i``'s points are ``points[offsets[i]:offsets[i + 1]]``."""
        if self._offsets is None:
            self._offsets = self._read("offsets")
        return self._offsets

    def rows(self, split: str) -> np.ndarray:
        """The rows of ``split`` (``train``, ``val``, ``test``)."""
        return self._read(f"splits/{split}")

    def frames(self, rows: np.ndarray) -> np.ndarray:
        """The store frame of each row."""
        return self._read("frames")[rows]

    def clouds(self, rows: np.ndarray) -> list[np.ndarray]:
        """``(n_i, 3)`` float32 ground-truth camera-frame clouds of ``rows``: one read per run of consecutive rows."""
        offsets = self.offsets
        clouds = []
        for first, stop in consecutive_runs(rows):
            base = int(offsets[first])
            points = self._read("points", slice(base, int(offsets[stop])), _rows_named(first, stop))
            clouds += [points[int(offsets[r]) - base : int(offsets[r + 1]) - base] for r in range(first, stop)]
        return clouds

    def rgb(self, rows: np.ndarray) -> torch.Tensor:
        """``(n, 3, h, w)`` float32 in ``[0, 1]``: the images of ``rows`` at the network input size (one read per run
        of consecutive rows)."""
        runs = [self._read("rgb", slice(first, stop), _rows_named(first, stop))
                for first, stop in consecutive_runs(rows)]
        images = np.concatenate(runs) if runs else np.zeros((0, 1, 1, 3), np.uint8)
        return torch.from_numpy(images).permute(0, 3, 1, 2).float().div_(255.0)

    def perturbations(self, stage: str, split: str) -> np.ndarray:
        """``(n, 6)`` the fixed ``[tx, ty, tz, rx, ry, rz]`` of ``stage`` on the rows of ``split``."""
        return self._read(f"eval/{stage}/{split}/perturbation", what=f"the {split} split")

    def perturbation_matrices(self, stage: str, split: str) -> np.ndarray:
        """``(n, 4, 4)`` the same perturbations as matrices ``H`` (``p_mis = H @ p_cam``)."""
        return pc.perturbation_matrices(self.perturbations(stage, split))

    def depth(self, stage: str, split: str) -> torch.Tensor:
        """``(n, 1, h, w)`` float32 network-input depth of the rows of ``split`` under ``stage``'s perturbations."""
        return torch.from_numpy(self._read(f"eval/{stage}/{split}/depth", what=f"the {split} split"))[:, None]


def write_inputs(path: Path, store_path: Path, settings: PrecomputeConfig, ranges: list[StageRange]) -> dict:
    """Write ``inputs.zarr`` at ``path`` from the frame store at ``store_path``; returns the stage summary.

    ``ranges`` are the trained ranges: the widest rotation and translation among them set the culling cone, and each
    gets fixed perturbations of the evaluation splits (seeded by ``settings.eval_seed``, the range's index and the
    split's)."""
    source = store.open_store(store_path)
    split_rows = {split: store.read(source[f"splits/{split}"], what=f"the {split} split") for split in SPLITS}
    frames = np.unique(np.concatenate(list(split_rows.values()))).astype(np.int64)
    row_of = {int(f): i for i, f in enumerate(frames)}
    out = zarr.open_group(str(path), mode="w")
    h, w = settings.input_height, settings.input_width
    out.create_array(
        "rgb", shape=(len(frames), h, w, 3), chunks=(1, h, w, 3), dtype="uint8", compressors=store.checked_zstd(3)
    )
    widest_rot = max(np.deg2rad(s.max_rotation_deg) for s in ranges)
    widest_t = max(s.max_translation_m for s in ranges)
    cameras = pc.StoreCameras(source)
    clouds, offsets = [], [0]
    for row, frame in enumerate(progress(frames, total=len(frames), desc="precompute")):
        camera = cameras.camera(int(frame))
        out["rgb"][row] = pc.resize_rgb(store.frame_image(source, int(frame)), w, h)
        points, ring = store.frame_points(source, int(frame))
        points = points[pc.subsample(points, ring, settings.subsample_rate, settings.subsample_mode)]
        cloud = pc.camera_frame_cloud(points, cameras.extrinsic(int(frame)))
        cloud = cloud[pc.cull_mask(cloud, camera, widest_rot, widest_t, settings.cull_margin_deg)]
        clouds.append(cloud)
        offsets.append(offsets[-1] + len(cloud))
    store.write_array(out, "frames", frames)
    store.write_array(out, "points", np.concatenate(clouds) if clouds else np.zeros((0, 3), np.float32))
    store.write_array(out, "offsets", np.asarray(offsets, dtype=np.int64))
    splits = out.require_group("splits")
    for split, members in split_rows.items():
        store.write_array(splits, split, np.array([row_of[int(f)] for f in members], dtype=np.int64))
    _write_evaluation_sets(out, path.parent / LCCNET, cameras, frames, clouds, settings, ranges)
    out.attrs.update(
        {
            "input_size": [h, w],
            "interpolation": settings.interpolation,
            "max_depth_m": settings.max_depth_m,
            "depth_encoding": settings.depth_encoding,
            "subsample": [settings.subsample_rate, settings.subsample_mode],
            "stages": [s.name for s in ranges],
        }
    )
    return {"frames": int(len(frames)), "points": int(offsets[-1]),
            "splits": {s: int(len(r)) for s, r in split_rows.items()},
            "mean_points_per_frame": round(offsets[-1] / max(1, len(frames)), 1)}


def _write_evaluation_sets(out: zarr.Group, csv_dir: Path, cameras: pc.StoreCameras, frames: np.ndarray,
                           clouds: list[np.ndarray], settings: PrecomputeConfig, ranges: list[StageRange]) -> None:
    """The fixed perturbations of every range on the evaluation splits, their depth images, and LCCNet's CSVs
    (``clouds``: the rows' clouds as written to ``points``)."""
    h, w = settings.input_height, settings.input_width
    csv_dir.mkdir(exist_ok=True)
    for stage_index, stage in enumerate(ranges):
        for split_index, split in enumerate(EVAL_SPLITS):
            rows = out["splits"][split][:]
            table = pc.fixed_perturbations(len(rows), stage.max_translation_m, stage.max_rotation_deg,
                                           (settings.eval_seed, stage_index, split_index), stage.translation_axes)
            group = out.require_group(f"eval/{stage.name}/{split}")
            store.write_array(group, "perturbation", table)
            depth = np.zeros((len(rows), h, w), dtype=np.float32)
            for k, row in enumerate(rows):
                H = pc.perturbation_matrix(table[k])
                depth[k] = pc.perturbed_depth(clouds[row], H, cameras.camera(int(frames[row])), (h, w),
                                              settings.interpolation, settings.max_depth_m, settings.depth_encoding)
            store.write_array(group, "depth", depth)
            pc.write_lccnet_csv(csv_dir / f"{split}_RT_{stage.name}.csv", frames[rows], table)
