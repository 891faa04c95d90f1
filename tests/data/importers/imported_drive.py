"""Running ``calibpipe import`` in-process and reading back what it wrote, for the importer tests."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from pipeline.cli import main
from pipeline.io.mcap_reader import DriveReader
from pipeline.io.tf_tree import lookup


def run(argv: list[str]) -> int:
    """``calibpipe ARGV``'s exit status (0 when it returns)."""
    try:
        main(["-q", *argv])
    except SystemExit as exc:
        return int(exc.code)
    return 0


def one_line_error(capsys, code: int, argv: list[str], *expected: str) -> str:
    """Run ``argv``, check its exit status and that stderr is one ``error:`` line holding every ``expected`` text."""
    assert run(argv) == code
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    for text in expected:
        assert text in err, err
    return err


def drive_tf(path: Path) -> np.ndarray:
    """The drive's camera-from-LiDAR transform, as calibrate looks it up in its ``/tf_static``."""
    reader = DriveReader(path)
    info = reader.camera_info(reader.topic_for("camera_info"))
    cloud = next(reader.clouds(reader.topic_for("cloud"), [0]))
    return lookup(reader.static_transforms(), info.frame_id, cloud.stamp.frame_id)


def decoded(path: Path, topic: str) -> list:
    """Every message of ``topic``, decoded."""
    with open(path, "rb") as f:
        return [m for _, _, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            topics=[topic])]
