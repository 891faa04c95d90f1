"""Opening drives and their index: truncated and damaged files, files without a summary, files that are
not MCAP, missing paths."""

from __future__ import annotations

import numpy as np
import pytest
from mcap.reader import FOOTER_SIZE, make_reader
from mcap.stream_reader import MAGIC_SIZE
from mcap.writer import IndexType
from mcap.writer import Writer as McapWriter

from pipeline.io.mcap_reader import DriveError, DriveReader
from tests.io.mcap_drives import cut_copy, finite_xyz, read_footer


def test_truncated_file_reads_what_is_there(ros2, tmp_path):
    path, truth = ros2
    cut = cut_copy(path, tmp_path, fraction=0.6)
    with DriveReader(path) as full, DriveReader(cut) as reader:
        inv = reader.inventory
        assert inv.truncated is not None and inv.truncated.startswith("cut inside a chunk record at byte ")
        assert f" of {cut.stat().st_size} (" in inv.truncated and "messages of the" in inv.truncated
        assert reader.warnings == [f"{cut}: truncated: {inv.truncated}"]
        topics = {t.topic: t.count for t in inv.topics}
        full_topics = {t.topic: t.count for t in full.inventory.topics}
        assert 0 < sum(topics.values()) < sum(full_topics.values())
        assert all(topics[t] <= full_topics[t] for t in topics)
        for topic in ("/velodyne_points", "/camera/png/compressed"):
            stamps = reader.stamps(topic)
            assert len(stamps) == topics[topic] and stamps == full.stamps(topic)[: len(stamps)]
        n = topics["/ouster/points"]
        assert n >= 1
        for cloud, i in zip(reader.clouds("/ouster/points", range(n)), range(n)):
            assert cloud.xyz.tobytes() == finite_xyz(truth["clouds"]["/ouster/points"][i]).tobytes()
        assert len(reader.static_transforms()) == 2
        assert inv.end_ns < full.inventory.end_ns


def test_truncated_in_summary_section_reads_every_message(ros2, tmp_path):
    path, _ = ros2
    cut = cut_copy(path, tmp_path, size=path.stat().st_size - 40)
    with DriveReader(path) as full, DriveReader(cut) as reader:
        assert "every message was read" in reader.inventory.truncated
        assert reader.inventory.topics == full.inventory.topics
        assert reader.stamps("/hesai/points") == full.stamps("/hesai/points")


def test_truncated_before_any_message(ros2, tmp_path):
    path, _ = ros2
    cut = cut_copy(path, tmp_path, size=30)
    with DriveReader(cut) as reader:
        assert reader.inventory.topics == () and reader.inventory.start_ns is None
        assert reader.inventory.truncated.startswith("cut inside a header record at byte 8 of 30")
        with pytest.raises(DriveError, match="no PointCloud2/PointCloud topic with messages; topics: none"):
            reader.topic_for("cloud")


def test_damaged_summary_section(ros2, tmp_path):
    path, _ = ros2
    with open(path, "rb") as f:
        summary_start = read_footer(f).summary_start
    data = bytearray(path.read_bytes())
    footer_start = len(data) - FOOTER_SIZE - MAGIC_SIZE
    data[summary_start:footer_start] = np.random.default_rng(0).bytes(footer_start - summary_start)
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    with DriveReader(path) as full, DriveReader(damaged) as reader:
        (warning,) = reader.warnings
        assert warning.startswith(f"{damaged}: damaged: the summary section is unreadable (RecordLengthLimitExceeded")
        assert warning.endswith(f"at byte {summary_start} of {len(data)}; every message was read")
        assert reader.inventory.topics == full.inventory.topics
        assert reader.stamps("/camera/mono") == full.stamps("/camera/mono")


def test_finished_file_without_summary_is_indexed_by_a_scan(ros2, tmp_path):
    path, truth = ros2
    bare = tmp_path / "bare.mcap"  # the Hesai topic copied into a file with no statistics and no indexes
    with open(path, "rb") as src, open(bare, "wb") as dst:
        writer = McapWriter(dst, chunk_size=4096, index_types=IndexType.NONE, use_statistics=False,
                            repeat_channels=False, repeat_schemas=False)
        writer.start("ros2", "test")
        channel_ids = {}
        for schema, channel, message in make_reader(src).iter_messages(topics=["/hesai/points"]):
            if channel.id not in channel_ids:
                schema_id = writer.register_schema(schema.name, schema.encoding, schema.data)
                channel_ids[channel.id] = writer.register_channel(channel.topic, channel.message_encoding, schema_id)
            writer.add_message(channel_ids[channel.id], message.log_time, message.data, message.publish_time)
        writer.finish()
    with DriveReader(bare) as reader:
        assert reader.warnings == [] and reader.inventory.truncated is None
        assert [(t.topic, t.count) for t in reader.inventory.topics] == [("/hesai/points", 3)]
        assert [s.stamp_ns for s in reader.stamps("/hesai/points")] == truth["cloud_stamps"]
        (cloud,) = reader.clouds("/hesai/points", [2])
        assert cloud.xyz.tobytes() == finite_xyz(truth["clouds"]["/hesai/points"][2]).tobytes()


@pytest.mark.parametrize(
    "content, why",
    [
        (b"", "empty file"),
        (b"\x89MC", "only 3 bytes"),
        (np.random.default_rng(0).bytes(4096), "starts with bytes "),
        (b"\x89MCAP0\r\n", None),  # the magic alone: a file cut right after it is an MCAP with nothing in it
    ],
)
def test_not_mcap(tmp_path, content, why):
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    if why is None:
        with DriveReader(path) as reader:
            assert reader.inventory.topics == () and reader.inventory.truncated is not None
        return
    with pytest.raises(DriveError) as error:
        DriveReader(path)
    assert str(error.value).startswith(f"{path}: not an MCAP file ({why}")


def test_missing_path_and_directory(tmp_path):
    with pytest.raises(DriveError, match=r"nope\.mcap: no such file$"):
        DriveReader(tmp_path / "nope.mcap")
    with pytest.raises(DriveError, match="is a directory, expected an MCAP file"):
        DriveReader(tmp_path)


def test_foxglove_truncated(foxglove, tmp_path):
    path, _ = foxglove
    cut = cut_copy(path, tmp_path, fraction=0.6)
    with DriveReader(cut) as reader:
        assert reader.inventory.truncated is not None
        counts = {t.topic: t.count for t in reader.inventory.topics}
        assert counts["/points/type1"] == 2
        assert len(list(reader.clouds("/points/type1", [0, 1]))) == 2
