"""The ``import`` group: ``calibpipe import FORMAT SOURCE --out drive.mcap``, other recordings as ROS 2 MCAP drives.

Each format is one command here that builds its source (:mod:`pipeline.data.importers`) and hands it to
:func:`_write` with the options every format shares (:func:`output_options`: ``--out``, ``--force``, ``--frames``,
``--vehicle``, ``-q``). A new format adds a command of a few lines; the library is imported only when a command runs,
so ``calibpipe --help`` loads no numpy, cv2 or torch. The group is registered in :mod:`pipeline.cli.app`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import click

from pipeline.core.progress import set_quiet

if TYPE_CHECKING:
    from pipeline.data.importers.source import ImportSource

# the --camera choices of each format (pipeline.data.importers.kitti holds the same; a test keeps them equal)
KITTI_RAW_CAMERAS = ("image_00", "image_01", "image_02", "image_03")
KITTI_ODOMETRY_CAMERAS = ("image_0", "image_1", "image_2", "image_3")


@click.group("import")
def import_group() -> None:
    """Write a dataset's recording as a ROS 2 MCAP drive that `calibpipe calibrate` reads with no topic options.

    Scans, images (png/jpeg bytes unchanged), CameraInfo and /tf_static with the source's extrinsic: docs/import.md."""


def output_options(func: Callable) -> Callable:
    """The options every format shares."""
    func = click.option("-q", "--quiet", is_flag=True, help="No progress bar (as `calibpipe -q`).")(func)
    func = click.option("--vehicle", metavar="ID",
                        help="Write MCAP metadata vehicle=ID (for calibrate.fleet.vehicle_from: metadata).")(func)
    func = click.option("--frames", metavar="START:STOP:STEP",
                        help="Import these frames only (positions from 0, as a Python slice; e.g. 0:100:5).")(func)
    func = click.option("--force", is_flag=True, help="Replace an existing --out.")(func)
    func = click.option("--out", required=True, type=click.Path(path_type=Path), metavar="FILE.mcap",
                        help="The drive to write (written to a temporary name, renamed when complete).")(func)
    return func


def _period_ns(period: str | None) -> int | None:
    """``--period SECONDS`` as integer nanoseconds, read exactly (``0.1`` -> 100000000)."""
    if period is None:
        return None
    from decimal import Decimal, InvalidOperation

    from pipeline.data.importers.source import ImportUsageError

    try:
        seconds = Decimal(period)
    except InvalidOperation:
        seconds = None
    if seconds is None or not seconds.is_finite() or seconds <= 0 or (seconds * 10**9) % 1:
        raise ImportUsageError(f"--period {period}: expected a positive time in seconds, to the nanosecond at most "
                               "(e.g. 0.1)")
    return int(seconds * 10**9)


def _print_warnings(source: ImportSource, printed: int) -> int:
    """Print the source's ``warnings`` (a list of one-line notes, where it keeps one) after the first ``printed``;
    how many it holds now."""
    notes = list(getattr(source, "warnings", ()))
    for note in notes[printed:]:
        click.echo(f"warning: {note}", err=True)
    return len(notes)


def _write(make_source: Callable[[], ImportSource], out: Path, force: bool, frames: str | None,
           vehicle: str | None, quiet: bool) -> None:
    """Check the shared options, build the source, stream it into ``out`` and say what was written."""
    from pipeline.data.importers.drive_output import check_output, check_vehicle, write_drive
    from pipeline.data.importers.selection import FrameSelection, parse_frames

    if quiet:
        set_quiet(True)
    selection = FrameSelection() if frames is None else parse_frames(frames)
    check_output(out, force)  # refused before the source is read
    check_vehicle(vehicle)
    started = time.perf_counter()
    source = make_source()
    printed = _print_warnings(source, 0)
    try:
        summary = write_drive(source, out, selection, vehicle=vehicle, force=force)
    finally:
        _print_warnings(source, printed)
    seconds = time.perf_counter() - started
    span_s = (summary.end_ns - summary.start_ns) / 1e9
    click.echo(f"import: {summary.scans} scans, {summary.images} images ({span_s:.1f} s of drive) -> {summary.path} "
               f"({summary.size_bytes / 1e6:.1f} MB in {seconds:.1f} s)")


@import_group.command("kitti-raw")
@click.argument("drive_dir", type=click.Path(path_type=Path))
@click.option("--camera", type=click.Choice(KITTI_RAW_CAMERAS), default="image_02", show_default=True,
              help="The rectified camera: image_00/01 grey, image_02/03 colour (left/right).")
@click.option("--calib-dir", type=click.Path(path_type=Path), metavar="DIR",
              help="Where calib_velo_to_cam.txt and calib_cam_to_cam.txt lie (default: the drive's DATE/ folder).")
@click.option("--period", metavar="SECONDS", help="Stamp a folder that has no timestamps.txt every SECONDS.")
@output_options
def kitti_raw_command(drive_dir: Path, camera: str, calib_dir: Path | None, period: str | None, out: Path,
                      force: bool, frames: str | None, vehicle: str | None, quiet: bool) -> None:
    """A KITTI raw drive DATE/DATE_drive_NNNN_sync (synced and rectified; not _extract)."""
    period_ns = _period_ns(period)

    def source() -> ImportSource:
        from pipeline.data.importers.kitti import KittiRawSource

        return KittiRawSource(drive_dir, camera, calib_dir, period_ns)

    _write(source, out, force, frames, vehicle, quiet)


@import_group.command("kitti-odometry")
@click.argument("seq_dir", type=click.Path(path_type=Path))
@click.option("--camera", type=click.Choice(KITTI_ODOMETRY_CAMERAS), default="image_2", show_default=True,
              help="The rectified camera: image_0/1 grey, image_2/3 colour (left/right).")
@click.option("--period", metavar="SECONDS", help="Stamp frames every SECONDS where the sequence has no times.txt.")
@output_options
def kitti_odometry_command(seq_dir: Path, camera: str, period: str | None, out: Path, force: bool,
                           frames: str | None, vehicle: str | None, quiet: bool) -> None:
    """A KITTI odometry sequence folder (velodyne/, image_X/, calib.txt, times.txt)."""
    period_ns = _period_ns(period)

    def source() -> ImportSource:
        from pipeline.data.importers.kitti import KittiOdometrySource

        return KittiOdometrySource(seq_dir, camera, period_ns)

    _write(source, out, force, frames, vehicle, quiet)


@import_group.command("frames")
@click.argument("root", metavar="DIR", type=click.Path(path_type=Path))
@click.option("--calib", required=True, type=click.Path(path_type=Path), metavar="FILE",
              help="The extrinsic and camera: a CLAIM gt.json (rotation quaternion w, x, y, z) or one file of "
                   "calibrate's --initial and --intrinsics keys.")
@click.option("--period", metavar="SECONDS", help="Stamp frame k at k x SECONDS (this or --stamps).")
@click.option("--stamps", type=click.Path(path_type=Path), metavar="FILE",
              help="One time in seconds a line, line k for frame k in the stems' order (this or --period).")
@output_options
def frames_command(root: Path, calib: Path, period: str | None, stamps: Path | None, out: Path, force: bool,
                   frames: str | None, vehicle: str | None, quiet: bool) -> None:
    """Clouds and images of a folder, paired by name: DIR/pcd/ or DIR/velodyne/ (.pcd, .bin), DIR/img/ or
    DIR/image/ (.png, .jpg)."""
    period_ns = _period_ns(period)

    def source() -> ImportSource:
        from pipeline.data.importers.frames import FramesSource

        return FramesSource(root, calib, period_ns, stamps)

    _write(source, out, force, frames, vehicle, quiet)


@import_group.command("rosbag")
@click.argument("bag", type=click.Path(path_type=Path))
@click.option("--lidar-topic", metavar="TOPIC", help="The PointCloud2 topic, when the bag has several.")
@click.option("--image-topic", metavar="TOPIC", help="The Image or CompressedImage topic, when the bag has several.")
@click.option("--camera-info-topic", metavar="TOPIC", help="The CameraInfo topic, when the bag has several.")
@click.option("--initial", type=click.Path(path_type=Path), metavar="FILE",
              help="T_cam_lidar (calibrate's --initial forms), used instead of the bag's transforms.")
@output_options
def rosbag_command(bag: Path, lidar_topic: str | None, image_topic: str | None, camera_info_topic: str | None,
                   initial: Path | None, out: Path, force: bool, frames: str | None, vehicle: str | None,
                   quiet: bool) -> None:
    """A ROS 1 .bag file or a ROS 2 bag folder (needs the import extra: pip install 'calibpipe[import]')."""

    def source() -> ImportSource:
        from pipeline.data.importers.rosbag import RosbagSource

        return RosbagSource(bag, lidar_topic, image_topic, camera_info_topic, initial)

    _write(source, out, force, frames, vehicle, quiet)
