"""``--write-tf``: the corrected edge of the drive's own tf tree as an MCAP ``/tf_static``, read back with mcap_ros2."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from mcap_ros2.reader import read_ros2_messages

from pipeline.calibrate.batch import calibrate_batch
from pipeline.calibrate.user_inputs import DriveOptions
from pipeline.core.geometry import invert_transform
from pipeline.io.ros2_transforms import rigid_from_tf_message
from tests.calibrate.drives import REFINING


def _tf_static(path: Path) -> list:
    with open(path, "rb") as f:
        return [(m.channel.topic, m.log_time_ns, m.ros_msg) for m in read_ros2_messages(f)]


def test_the_tf_file_holds_the_corrected_edge_of_the_drives_tree(drive, tmp_path):
    path, truth = drive
    drive_tf = [m for m in _tf_static(path) if m[0] == "/tf_static"]
    edges = [edge for _, _, msg in drive_tf for edge in rigid_from_tf_message(msg)]
    assert len(edges) == 2  # base_link -> LiDAR and base_link -> camera: the result is published under base_link
    summary = calibrate_batch([path], tmp_path / "out", [], REFINING, DriveOptions(), write_tf="tf.mcap",
                              tf_with_initial=True)
    folder = tmp_path / "out" / path.stem
    report = json.loads((folder / "report.json").read_text())
    assert summary["succeeded"] == 1
    (topic, log_time, message), = _tf_static(folder / "tf.mcap")
    assert topic == "/tf_static" and log_time == max(t for _, t, _ in drive_tf) + 1  # after the drive's own: it wins
    assert report["initial"]["tf_static_logged_ns"] == log_time - 1
    (parent, child, T_result, _), (parent_i, child_i, T_initial, _) = rigid_from_tf_message(message)
    camera = truth["camera_frame"]
    assert (parent, child, parent_i, child_i) == ("base_link", camera, "base_link", f"{camera}_initial")
    T_base_lidar = next(T for p, c, T, _ in edges if p == "base_link" and c != camera)
    # composed with the drive's own LiDAR edge, each gives the report's T_cam_lidar
    np.testing.assert_allclose(invert_transform(T_result) @ T_base_lidar, report["result"]["T_cam_lidar"], atol=1e-9)
    np.testing.assert_allclose(invert_transform(T_initial) @ T_base_lidar, report["initial"]["T_cam_lidar"],
                               atol=1e-9)
    T_base_camera = next(T for p, c, T, _ in edges if c == camera)
    np.testing.assert_allclose(T_initial, T_base_camera, atol=1e-9)  # the initial guess is the drive's own edge


def test_the_cli_writes_it_beside_a_single_report_and_refuses_a_path_in_a_batch(drive, tmp_path):
    path, _ = drive
    env = {**os.environ, "CALIBPIPE_QUIET": "1"}
    done = subprocess.run([sys.executable, "-m", "pipeline", "calibrate", str(path), "--out", "r.json", "--no-chain",
                           "--write-tf", "corrected.mcap"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=300, env=env)
    assert done.returncode == 0, done.stderr
    assert "tf: corrected.mcap" in done.stdout
    (_, _, message), = _tf_static(tmp_path / "corrected.mcap")
    assert len(rigid_from_tf_message(message)) == 1  # no --tf-initial: the result alone
    refused = subprocess.run([sys.executable, "-m", "pipeline", "calibrate", str(path), str(path), "--out-dir", "o",
                              "--no-chain", "--write-tf", "sub/tf.mcap"], cwd=tmp_path, capture_output=True,
                             text=True, timeout=120, env=env)
    assert refused.returncode == 2 and "--write-tf sub/tf.mcap: in a batch it is a file name" in refused.stderr
