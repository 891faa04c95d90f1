"""A synthetic drive, untrained models and drive rewriters for the calibrate tests.

The drives are real ROS 2 MCAP files rendered by the synthetic world; the models are real (untrained, seeded) LCCNet
networks saved as the train stage saves them, so the chain runs for real; their corrections are arbitrary, which is
what the score gate is for. Error drives are rewritten copies of the synthetic one (a topic dropped, images garbled)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from mcap.reader import make_reader
from mcap.writer import Writer

from pipeline.calibrate.chain import ModelChain
from pipeline.config import CalibrateConfig, RefineConfig, SynthConfig
from pipeline.learn.model_file import load_model

AXES = ("x", "y", "z", "roll", "pitch", "yaw")


# validation figures that count every axis as learned, so these untrained models move all six
LEARNED = {"error": {axis: 1.0 for axis in AXES}, "baseline": {axis: 25.0 for axis in AXES}}


# one scan every 6 m: six distinct views by the vehicle's motion (pipeline.calibrate.views), as the tests of the
# multi-view verdict need; a drive of consecutive 10 Hz scans (0.3 m apart) would be one view
SYNTH = SynthConfig(seed=3, drive_frames=6, width=192, height=120, drive_lidar_layout="velodyne", drive_image="jpeg",
                    drive_frame_spacing_m=6.0)


# the chain and its score gate alone (calibrate.refine off); the refinement has its own tests with REFINING
SETTINGS = CalibrateConfig(min_frames=3, min_points_in_view=50, batch_size=4, threads=1, device="cpu",
                           refine=RefineConfig(enabled=False))
REFINING = replace(SETTINGS, refine=RefineConfig())


CPU = torch.device("cpu")


def chain_of(models: Path) -> ModelChain:
    return ModelChain([load_model(p, CPU) for p in sorted(models.rglob("model.pt"))], SETTINGS.min_axis_gain)


def rewrite_drive(src: Path, dst: Path, drop: tuple[str, ...] = (), edit=None,
                  metadata: dict[str, str] | None = None) -> Path:
    """Copy a drive message by message (same schemas, channels and times), dropping topics or editing payloads;
    ``metadata`` adds a metadata record ``fleet`` with those entries."""
    with open(src, "rb") as f_in, open(dst, "wb") as f_out:
        reader = make_reader(f_in)
        writer = Writer(f_out)
        writer.start(profile=reader.get_header().profile, library="test")
        schemas, channels = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.topic in drop:
                continue
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(channel.topic, channel.message_encoding,
                                                               schemas[schema.id], channel.metadata)
            data = edit(channel.topic, message.data) if edit else message.data
            writer.add_message(channels[channel.id], message.log_time, data, message.publish_time, message.sequence)
        if metadata is not None:
            writer.add_metadata("fleet", metadata)
        writer.finish()
    return dst


def rewrite_validation(models: Path, out: Path, validation: dict) -> Path:
    """Copies of the model files under ``models`` into ``out`` with other validation figures."""
    for path in sorted(models.rglob("model.pt")):
        state = torch.load(path, weights_only=True)
        state["validation"] = validation
        target = out / path.relative_to(models)
        target.parent.mkdir(parents=True, exist_ok=True)
        torch.save(state, target)
    return out


def poison_clouds(path: Path, dst: Path, every_point_of: set[int]) -> Path:
    """NaN and inf in every scan (the first 500 points NaN, the next 100 inf); scans in ``every_point_of`` all NaN."""
    from mcap_ros2.decoder import DecoderFactory

    from pipeline.io.pointcloud2 import dtype_from_fields

    decoders: dict = {}
    seen = {"n": -1}

    def poison(topic, data):
        if topic != "/velodyne_points":
            return data
        seen["n"] += 1
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            channel = next(c for c in summary.channels.values() if c.topic == topic)
            schema = summary.schemas[channel.schema_id]
        decode = decoders.setdefault(topic, DecoderFactory().decoder_for("cdr", schema))
        msg = decode(data)
        start = len(data) - 1 - len(msg.data)  # uint8[] data, then the one-byte is_dense
        assert data[start:start + len(msg.data)] == msg.data
        points = np.frombuffer(msg.data, dtype_from_fields(msg.fields, msg.point_step)).copy()
        if seen["n"] in every_point_of:
            points["x"] = np.nan
        else:
            points["x"][:500] = np.nan
            points["z"][500:600] = np.inf
        return data[:start] + points.tobytes() + data[start + len(msg.data):]

    return rewrite_drive(path, dst, edit=poison)


def as_foxglove(path: Path, dst: Path) -> Path:
    """The same drive re-recorded with Foxglove's protobuf schemas: the same points (x, y, z float32), JPEG bytes,
    intrinsics, static transforms, header stamps and log times."""
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
    from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
    from foxglove_schemas_protobuf.PointCloud_pb2 import PointCloud
    from mcap_protobuf.writer import Writer as ProtobufWriter
    from mcap_ros2.decoder import DecoderFactory

    from pipeline.core.geometry import matrix_to_quaternion_xyzw
    from pipeline.io.pointcloud2 import cloud_to_array, xyz_float32
    from pipeline.io.ros2_schemas import ns_from_time_msg
    from pipeline.io.ros2_transforms import rigid_from_tf_message

    with open(path, "rb") as f_in, open(dst, "wb") as f_out, ProtobufWriter(f_out) as out:
        for _, channel, message, msg in make_reader(f_in, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                log_time_order=True):
            stamp = ns_from_time_msg(msg.header.stamp) if hasattr(msg, "header") else 0
            if channel.topic == "/tf_static":
                transforms = []
                for parent, child, T, t_ns in rigid_from_tf_message(msg):
                    ft = FrameTransform(parent_frame_id=parent, child_frame_id=child)
                    ft.translation.x, ft.translation.y, ft.translation.z = T[:3, 3]
                    ft.rotation.x, ft.rotation.y, ft.rotation.z, ft.rotation.w = matrix_to_quaternion_xyzw(T[:3, :3])
                    ft.timestamp.FromNanoseconds(t_ns)
                    transforms.append(ft)
                new = FrameTransforms(transforms=transforms)
            elif channel.topic.endswith("camera_info"):
                new = CameraCalibration(frame_id=msg.header.frame_id, width=msg.width, height=msg.height,
                                        distortion_model=msg.distortion_model, D=list(msg.d), K=list(msg.k))
                new.timestamp.FromNanoseconds(stamp)
            elif channel.topic.endswith("/compressed"):
                new = CompressedImage(frame_id=msg.header.frame_id, format=msg.format, data=msg.data)
                new.timestamp.FromNanoseconds(stamp)
            else:
                xyz = np.ascontiguousarray(xyz_float32(cloud_to_array(msg)))
                new = PointCloud(frame_id=msg.header.frame_id, point_stride=12, data=xyz.tobytes())
                for k, name in enumerate("xyz"):
                    new.fields.append(PackedElementField(name=name, offset=4 * k, type=PackedElementField.FLOAT32))
                new.timestamp.FromNanoseconds(stamp)
            out.write_message(channel.topic, new, log_time=message.log_time, publish_time=message.publish_time)
    return dst
