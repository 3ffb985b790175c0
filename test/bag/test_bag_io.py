"""Bags written by the tools are standard rosbag2 MCAP: rosbags and mcap-ros2-support read them; errors name files."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from msg_adapters import RosbagsTypes, make_typestore
from rumpl_ros.bag import BagError, BagReader, BagWriter


def test_rosbags_reads_every_topic_with_embedded_schemas(small_bag: Path) -> None:
    from rosbags.highlevel import AnyReader

    with AnyReader([small_bag]) as reader:  # no default typestore: the schemas in the file must suffice
        topics = {c.topic: c.msgtype for c in reader.connections}
        decoded = {}
        for conn, _t, raw in reader.messages():
            decoded.setdefault(conn.topic, reader.deserialize(raw, conn.msgtype))
    assert topics["/tf_static"] == "tf2_msgs/msg/TFMessage"
    assert topics["/cam0/camera_info"] == "sensor_msgs/msg/CameraInfo"
    assert topics["/cam0/keypoints"] == "sensor_msgs/msg/PointCloud2"
    assert topics["/ground_truth/skeletons"] == "sensor_msgs/msg/PointCloud2"
    assert [t.child_frame_id for t in decoded["/tf_static"].transforms] == [f"cam{i}_optical_frame" for i in range(3)]
    assert decoded["/cam0/camera_info"].k[0] > 0
    assert decoded["/cam0/camera_info"].header.frame_id == "cam0_optical_frame"


def test_mcap_ros2_support_decodes_the_bag(small_bag: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with small_bag.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        first: dict[str, Any] = {}
        for _schema, channel, _message, msg in reader.iter_decoded_messages():
            first.setdefault(channel.topic, msg)
    assert header.profile == "ros2"
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    info = first["/cam1/camera_info"]
    assert info.width > 0 and len(info.k) == 9 and info.header.frame_id == "cam1_optical_frame"
    cloud = first["/ground_truth/skeletons"]
    assert cloud.point_step == 24 and cloud.width == 17 and [f.name for f in cloud.fields][:3] == ["x", "y", "z"]
    tf = first["/tf_static"].transforms[0]
    q = np.array([tf.transform.rotation.x, tf.transform.rotation.y, tf.transform.rotation.z, tf.transform.rotation.w])
    assert tf.header.frame_id == "world" and abs(np.linalg.norm(q) - 1) < 1e-9


def test_bag_folder_has_version_8_metadata(tmp_path: Path) -> None:
    import yaml

    typestore = make_typestore()
    factory = RosbagsTypes(typestore)
    with BagWriter(tmp_path / "folder_bag", typestore) as bag:
        bag.add_topic("/chatter", "std_msgs/msg/String")
        bag.write("/chatter", 5, factory.new("std_msgs/msg/String", data="hi"))
    meta = yaml.safe_load((tmp_path / "folder_bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 8 and meta["storage_identifier"] == "mcap"
    with BagReader(tmp_path / "folder_bag") as reader:
        (message,) = list(reader.messages())
        assert reader.deserialize(message).data == "hi"


def test_writer_refuses_to_overwrite_and_leaves_nothing_on_failure(tmp_path: Path) -> None:
    typestore = make_typestore()
    out = tmp_path / "x.mcap"
    out.write_bytes(b"keep me")
    with pytest.raises(BagError, match=r"x\.mcap: exists already"):
        BagWriter(out, typestore).open()
    fresh = tmp_path / "y.mcap"
    with pytest.raises(RuntimeError), BagWriter(fresh, typestore) as bag:
        bag.add_topic("/chatter", "std_msgs/msg/String")
        raise RuntimeError("boom")
    assert out.read_bytes() == b"keep me"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.mcap"]


def test_truncated_bag_gives_a_clear_error_naming_the_file(small_bag: Path, tmp_path: Path) -> None:
    data = small_bag.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match=r"cut\.mcap: cannot read bag .*truncated"), BagReader(cut) as reader:
        list(reader.messages())


def test_corrupt_or_missing_bags_give_clear_errors(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"\x89MCAP0\r\n" + os.urandom(4000))
    with pytest.raises(BagError, match=r"garbage\.mcap: cannot read bag"):
        BagReader(garbage).open()
    with pytest.raises(BagError, match=r"nothere\.mcap: no such bag"):
        BagReader(tmp_path / "nothere.mcap").open()
    (tmp_path / "folder").mkdir()
    with pytest.raises(BagError, match=r"folder: a folder without metadata\.yaml"):
        BagReader(tmp_path / "folder").open()
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    with pytest.raises(BagError, match=r"notes\.txt: not a bag"):
        BagReader(text).open()

