"""rosbag2-compatible MCAP: BagWriter/BagReader round trips, independent readers, damaged files."""
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.interfaces import MessageDefinitionFormat, QosDurability, QosHistory, QosReliability
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.typesys import get_types_from_msg
from rclpy.serialization import deserialize_message, serialize_message
from visualization_msgs.msg import MarkerArray

from msg_adapters import bag_schemas
from msg_adapters.bag import BagNotFoundError, BagReadError, BagReader, BagWriter
from msg_adapters.bag_schemas import DELIMITER, message_definition
from msg_adapters.objects import encode_marker_objects, encode_odometry
from msg_adapters.outputs import encode_diagnostics, encode_trajectories
from tgn_ros.predictions import Predictions
from tgn_ros.types import ObjectObservation

T0_NS = 1_700_000_000_000_000_000
TOPICS = {
    "/objects": "visualization_msgs/msg/MarkerArray",
    "/odom": "nav_msgs/msg/Odometry",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/trajectories": "trajectory_msgs/msg/MultiDOFJointTrajectory",
}


def _messages(n):
    """n steps of 4 messages (one per topic) at 2 Hz; deterministic values."""
    out = []
    for k in range(n):
        t = T0_NS * 1e-9 + 0.5 * k
        ns = T0_NS + 500_000_000 * k
        obs = [ObjectObservation(str(i), "vehicle", t, 10.0 * i + k, -2.0 * i, 0.1 * i, vx=1.0, vy=0.5)
               for i in range(3)]
        pos = np.arange(2 * 12 * 2, dtype=float).reshape(2, 12, 2) + k
        pred = Predictions(t, "map", 0.5, ["0", "1"], pos, np.ones((2, 12, 2)), [], [], np.zeros((0, 3)),
                           [], np.zeros((0, 3)), [])
        out += [("/objects", encode_marker_objects(obs, t, "map"), ns),
                ("/odom", encode_odometry(obs[1]), ns + 1),
                ("/diagnostics", encode_diagnostics("tgn", k % 3, f"step {k}", {"k": k}, t), ns + 2),
                ("/trajectories", encode_trajectories(pred), ns + 3)]
    return out


def same(a, b):
    """Equal values.  ``a`` goes through CDR first: float32 fields hold a python float until
    serialized.  (Comparing the CDR bytes is no good: fastcdr leaves alignment padding unset.)"""
    return type(a) is type(b) and deserialize_message(serialize_message(a), type(a)) == b


def _write(path, msgs, **kw):
    with BagWriter(path, **kw) as w:
        for topic, typ in TOPICS.items():
            w.add_topic(topic, typ, qos_reliability="best_effort" if topic == "/odom" else "reliable")
        for topic, msg, ns in msgs:
            w.write(topic, msg, ns)
    return Path(path)


@pytest.fixture(scope="module")
def msgs():
    return _messages(6)


@pytest.fixture(scope="module")
def bag_file(tmp_path_factory, msgs):
    return _write(tmp_path_factory.mktemp("bag") / "run.mcap", msgs)


@pytest.mark.parametrize("compression", ["zstd", "lz4", None])
def test_roundtrip(tmp_path, msgs, compression):
    path = _write(tmp_path / "b.mcap", msgs, compression=compression)
    assert path.is_file() and not (tmp_path / "b.mcap.part").exists()
    r = BagReader(path)
    assert r.topics() == TOPICS
    got = list(r.messages())
    assert r.profile == "ros2"
    assert [(t, ns) for t, _, ns in got] == [(t, ns) for t, _, ns in msgs]
    for (_, a, _), (_, b, _) in zip(msgs, got):
        assert same(a, b)
    only = list(r.messages(topics=["/odom"]))
    assert [ns for _, _, ns in only] == [ns for t, _, ns in msgs if t == "/odom"]
    raw = next(r.messages(topics=["/objects"], raw=True))[1]
    assert isinstance(raw, bytes) and raw[:4] == b"\x00\x01\x00\x00"  # CDR little-endian header
    mixed = list(r.messages(topics=["/objects", "/odom"], raw_topics=["/objects"]))
    assert [type(m) for t, m, _ in mixed if t == "/objects"] == [bytes] * 6
    assert all(same(a, b) for (t, a, _), (_, b, _) in zip([m for m in msgs if m[0] == "/odom"],
                                                        [m for m in mixed if m[0] == "/odom"]))


def test_mcap_layout(bag_file, msgs):
    with open(bag_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        assert header.profile == "ros2"
        assert summary.statistics.message_count == len(msgs) and summary.chunk_indexes
        assert {s.name: s.encoding for s in summary.schemas.values()} == {t: "ros2msg" for t in TOPICS.values()}
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
            assert qos[0]["reliability"] == ("best_effort" if ch.topic == "/odom" else "reliable")
            assert qos[0]["history"] == "keep_last" and qos[0]["durability"] == "volatile"
            assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
        # a third decoder (mcap_ros2, pure python) reads the CDR with our schema text alone
        decoded = [(ch.topic, m) for _, ch, _, m in reader.iter_decoded_messages(topics=["/objects"])]
        assert decoded[0][1].markers[2].pose.position.x == pytest.approx(20.0)
        meta = [m for m in reader.iter_metadata()]
    (rosbag2_meta,) = [m for m in meta if m.name == "rosbag2"]
    info = yaml.safe_load(rosbag2_meta.metadata["serialized_metadata"])
    assert info["version"] == 9 and info["storage_identifier"] == "mcap" and info["ros_distro"] == "jazzy"
    assert info["message_count"] == len(msgs)
    assert info["starting_time"]["nanoseconds_since_epoch"] == T0_NS
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]} == \
        {t: len(msgs) // 4 for t in TOPICS}


def test_rosbags_reads_with_bag_definitions_only(bag_file, msgs):
    """rosbags builds its types from the schemas in the file (no typestore given)."""
    channel_meta = BagReader(bag_file).channel_metadata()
    with AnyReader([bag_file]) as ar:
        conns = {c.topic: c for c in ar.connections}
        assert {t: c.msgtype for t, c in conns.items()} == TOPICS
        for topic, c in conns.items():
            assert c.msgdef.format == MessageDefinitionFormat.MSG
            (qos,) = c.ext.offered_qos_profiles
            assert qos.history == QosHistory.KEEP_LAST and qos.depth == 10
            assert qos.durability == QosDurability.VOLATILE
            assert qos.reliability == (QosReliability.BEST_EFFORT if topic == "/odom" else QosReliability.RELIABLE)
            # the full definitions reproduce the installed type's RIHS01 hash exactly
            assert ar.typestore.hash_rihs01(c.msgtype) == channel_meta[topic]["topic_type_hash"]
        got = [(c.topic, ts, ar.deserialize(raw, c.msgtype)) for c, ts, raw in ar.messages()]
    assert [(t, ns) for t, ns, _ in got] == [(t, ns) for t, _, ns in msgs]
    by_topic = {}
    for (topic, ours, _), (_, _, theirs) in zip(msgs, got):
        by_topic.setdefault(topic, (ours, theirs))
    ours, theirs = by_topic["/objects"]
    assert [m.pose.position.x for m in theirs.markers] == [m.pose.position.x for m in ours.markers]
    assert theirs.markers[1].header.stamp.sec == ours.markers[1].header.stamp.sec
    assert theirs.markers[1].header.frame_id == "map" and theirs.markers[1].ns == "vehicle"
    ours, theirs = by_topic["/odom"]
    assert theirs.child_frame_id == "1"
    assert theirs.twist.twist.linear.x == pytest.approx(ours.twist.twist.linear.x)
    assert list(theirs.pose.covariance) == list(ours.pose.covariance)
    ours, theirs = by_topic["/diagnostics"]
    assert theirs.status[0].level == 0 and theirs.status[0].values[0].value == "0"
    ours, theirs = by_topic["/trajectories"]
    assert list(theirs.joint_names) == ["0", "1"] and len(theirs.points) == 12
    assert theirs.points[11].transforms[1].translation.y == ours.points[11].transforms[1].translation.y
    assert theirs.points[0].time_from_start.nanosec == 500_000_000


def test_rosbags_metadata_yaml_from_embedded_metadata(bag_file, tmp_path):
    """The embedded rosbag2 metadata is a valid v9 metadata.yaml (rosbags' directory reader)."""
    with open(bag_file, "rb") as f:
        (m,) = [m for m in make_reader(f).iter_metadata() if m.name == "rosbag2"]
    bag_dir = tmp_path / "bagdir"
    bag_dir.mkdir()
    (bag_dir / bag_file.name).write_bytes(bag_file.read_bytes())
    info = yaml.safe_load(m.metadata["serialized_metadata"])
    (bag_dir / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}))
    with Rosbag2Reader(bag_dir) as r:
        assert r.message_count == 24 and set(r.topics) == set(TOPICS)
        assert r.connections[0].ext.offered_qos_profiles[0].reliability == QosReliability.RELIABLE


def test_definition_text_layout():
    text, source = message_definition("visualization_msgs/msg/MarkerArray")
    assert source == "msg_files"
    blocks = text.split("\n" + DELIMITER)
    assert blocks[0] == bag_schemas._msg_file_text("visualization_msgs", "msg", "MarkerArray")
    names = [b.split("\n", 1)[0] for b in blocks[1:]]
    assert all(n.startswith("MSG: ") for n in names)
    names = [n[5:] for n in names]
    assert len(names) == len(set(names))  # every dependency once
    assert names[0] == "visualization_msgs/Marker"
    assert {"std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Pose", "geometry_msgs/Quaternion",
            "sensor_msgs/CompressedImage", "visualization_msgs/UVCoordinate"} <= set(names)
    # depth first: Pose's dependency Quaternion right after Pose
    assert names.index("geometry_msgs/Quaternion") == names.index("geometry_msgs/Pose") + 1


@pytest.mark.parametrize("typ", ["visualization_msgs/msg/MarkerArray", "nav_msgs/msg/Odometry",
                                 "diagnostic_msgs/msg/DiagnosticArray",
                                 "trajectory_msgs/msg/MultiDOFJointTrajectory"])
def test_introspection_fallback_matches_msg_files(typ):
    """Without .msg files the generated definitions describe the same fields (rosbags parses both)."""
    def parse(text):
        types = {}
        blocks = text.split("\n" + DELIMITER)
        types.update(get_types_from_msg(blocks[0], typ))
        for b in blocks[1:]:
            head, body = b.split("\n", 1)
            pkg, name = head[5:].split("/")
            types.update(get_types_from_msg(body, f"{pkg}/msg/{name}"))
        return {k: [(f[0], f[1]) for f in v[1]] for k, v in types.items()}

    files, s1 = message_definition(typ)
    generated, s2 = message_definition(typ, prefer_files=False)
    assert (s1, s2) == ("msg_files", "introspection")
    assert parse(files) == parse(generated)


def test_writer_falls_back_to_introspection(tmp_path, monkeypatch, msgs):
    monkeypatch.setattr(bag_schemas, "_msg_file_text", lambda *a: None)
    path = tmp_path / "gen.mcap"
    with BagWriter(path) as w:
        w.add_topic("/objects", TOPICS["/objects"])
        w.write("/objects", msgs[0][1], msgs[0][2])
        assert w.definition_sources == {TOPICS["/objects"]: "introspection"}
    with AnyReader([path]) as ar:
        (c, _, raw), = list(ar.messages())
        m = ar.deserialize(raw, c.msgtype)
        assert m.markers[1].pose.position.x == msgs[0][1].markers[1].pose.position.x
        assert ar.typestore.hash_rihs01(c.msgtype) == bag_schemas.type_description_hash(c.msgtype)


def test_writer_errors_and_defaults(tmp_path, msgs):
    path = tmp_path / "e.mcap"
    with BagWriter(path, compression=None) as w:
        w.add_topic("/objects", TOPICS["/objects"])
        w.add_topic("/objects", TOPICS["/objects"])  # same type again: no-op
        with pytest.raises(ValueError, match="already added"):
            w.add_topic("/objects", TOPICS["/odom"])
        with pytest.raises(ValueError, match="not added"):
            w.write("/nope", MarkerArray(), 1)
        with pytest.raises(TypeError, match="MarkerArray"):
            w.write("/objects", msgs[1][1], 1)
        with pytest.raises(ValueError):
            w.add_topic("/x", "not a type")
        with pytest.raises(ValueError, match="reliability"):
            w.add_topic("/y", TOPICS["/odom"], qos_reliability="sometimes")
        w.add_topic("/odom", TOPICS["/odom"])
        w.write("/odom", msgs[1][1])  # log time from the header stamp
        with pytest.raises(ValueError, match="log_time_ns"):
            w.write("/objects", MarkerArray())  # MarkerArray has no header
    ((topic, msg, ns),) = list(BagReader(path).messages())
    assert topic == "/odom" and ns == msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    with pytest.raises(ValueError, match="closed"):
        w.write("/odom", msg, 1)
    with pytest.raises(ValueError, match="compression"):
        BagWriter(tmp_path / "z.mcap", compression="gzip")


def test_writer_takes_serialized_bytes(tmp_path, msgs):
    from rclpy.serialization import serialize_message

    odom = msgs[1][1]
    path = tmp_path / "raw.mcap"
    with BagWriter(path, compression=None) as w:
        w.add_topic("/odom", TOPICS["/odom"])
        w.write("/odom", serialize_message(odom))                        # stamp read from the bytes
        w.write("/odom", bytearray(serialize_message(odom)), 5)          # bytearray + explicit time
        with pytest.raises(ValueError, match="CDR"):
            w.write("/odom", b"not cdr at all", 1)
    got = list(BagReader(path).messages())
    assert [m for _, m, _ in got] == [odom, odom]
    stamp = odom.header.stamp.sec * 1_000_000_000 + odom.header.stamp.nanosec
    assert sorted(ns for _, _, ns in got) == sorted([stamp, 5])


def test_exception_inside_with_keeps_part_file(tmp_path, msgs):
    path = tmp_path / "crash.mcap"
    with pytest.raises(RuntimeError):
        with BagWriter(path) as w:
            w.add_topic("/objects", TOPICS["/objects"])
            w.write("/objects", msgs[0][1], msgs[0][2])
            raise RuntimeError("recorder died")
    assert not path.exists()
    part = tmp_path / "crash.mcap.part"
    assert [t for t, _, _ in BagReader(part).messages()] == ["/objects"]  # still a complete file


def test_missing_and_invalid_files(tmp_path):
    with pytest.raises(BagNotFoundError) as ei:
        BagReader(tmp_path / "nope.mcap")
    assert isinstance(ei.value, FileNotFoundError) and isinstance(ei.value, BagReadError)
    assert "nope.mcap" in str(ei.value) and "does not exist" in ei.value.reason
    with pytest.raises(BagReadError, match="not a file"):
        BagReader(tmp_path)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file at all")
    with pytest.raises(BagReadError, match="magic"):
        list(BagReader(junk).messages())
    assert BagReader(junk).topics() == {}


# ------------------------------------------------------------------------------ damaged files

@pytest.fixture(scope="module")
def chunked(tmp_path_factory):
    """A bag with many small chunks and the byte range of each chunk (from the summary)."""
    msgs = _messages(10)
    path = _write(tmp_path_factory.mktemp("chunked") / "c.mcap", msgs, compression="zstd", chunk_size=3000)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    chunks = [(c.chunk_start_offset, c.chunk_start_offset + c.chunk_length, c.message_start_time,
               c.message_end_time) for c in summary.chunk_indexes]
    assert len(chunks) >= 5
    return path, msgs, sorted(chunks)


def _read_until_error(path):
    got = []
    with pytest.raises(BagReadError) as ei:
        for item in BagReader(path).messages():
            got.append(item)
    return got, ei.value


def test_truncated_bag_yields_readable_prefix(chunked, tmp_path):
    path, msgs, chunks = chunked
    data = path.read_bytes()
    full = [(t, ns) for t, _, ns in msgs]
    offsets = [0, 5, 8, 20, chunks[0][0] + 10]
    offsets += [end for _, end, _, _ in chunks[:-1]]                       # right after a chunk
    offsets += [(s + e) // 2 for s, e, _, _ in chunks]                      # inside a chunk
    offsets += [len(data) - 1, len(data) - 9]                               # footer / magic cut
    for off in sorted(set(offsets)):
        cut = tmp_path / f"cut_{off}.mcap"
        cut.write_bytes(data[:off])
        got, err = _read_until_error(cut)
        expected = sum(1 for _, _, ns in msgs if ns <= max([c[3] for c in chunks if c[1] <= off], default=-1))
        assert [(t, ns) for t, _, ns in got] == full[:expected], off
        assert err.path == str(cut) and ("truncated" in err.reason or "magic" in err.reason), err.reason
        if off >= len(data) - 9:
            assert len(got) == len(msgs)  # only the end is missing: every message was read
    # decoded values in the prefix are right (not just counted)
    cut = tmp_path / "cut_mid.mcap"
    cut.write_bytes(data[:chunks[2][1]])
    got, _ = _read_until_error(cut)
    assert len(got) > 0 and all(same(a, b) for (_, a, _), (_, b, _) in zip(msgs, got))


def test_corrupt_chunk_raises_after_good_chunks(tmp_path):
    msgs = _messages(10)
    path = _write(tmp_path / "raw.mcap", msgs, compression=None, chunk_size=3000)
    with open(path, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    data = bytearray(path.read_bytes())
    bad = chunks[3]
    data[bad.chunk_start_offset + bad.chunk_length - 20] ^= 0xFF  # inside chunk 3's records
    corrupt = tmp_path / "corrupt.mcap"
    corrupt.write_bytes(bytes(data))
    got, err = _read_until_error(corrupt)
    n_before = sum(1 for _, _, ns in msgs if ns <= chunks[2].message_end_time)
    assert [ns for _, _, ns in got] == [ns for _, _, ns in msgs[:n_before]]
    assert "corrupt" in err.reason and "crc" in err.reason.lower()


def test_topics_of_truncated_bag(chunked, tmp_path):
    path, _, chunks = chunked
    cut = tmp_path / "t.mcap"
    cut.write_bytes(path.read_bytes()[:chunks[-1][1] - 5])
    assert BagReader(cut).topics() == TOPICS  # channels were in the first chunks


def test_log_time_matches_header_stamp(bag_file):
    for topic, msg, ns in BagReader(bag_file).messages(topics=["/odom", "/trajectories"]):
        stamp_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        assert abs(ns - stamp_ns) < 1_000_000, topic  # within 1 ms (float-second stamps)
        assert math.isfinite(ns)


def test_foreign_channels_give_clear_errors(tmp_path):
    """A bag (not ours) with a type this install lacks, or a non-CDR channel."""
    from mcap.writer import Writer

    def foreign(path, schema_name, encoding):
        with open(path, "wb") as f:
            w = Writer(f)
            w.start(profile="ros2", library="test")
            sid = w.register_schema(schema_name, "ros2msg", b"int32 x\n")
            cid = w.register_channel("/foreign", encoding, sid)
            w.add_message(cid, log_time=5, data=b"\x00\x01\x00\x00\x07\x00\x00\x00", publish_time=5)
            w.finish()
        return path

    path = foreign(tmp_path / "f.mcap", "fancy_msgs/msg/Nope", "cdr")
    r = BagReader(path)
    assert r.topics() == {"/foreign": "fancy_msgs/msg/Nope"}
    assert [(t, d, ns) for t, d, ns in r.messages(raw=True)] == [("/foreign", b"\x00\x01\x00\x00\x07\x00\x00\x00", 5)]
    with pytest.raises(BagReadError, match="fancy_msgs/msg/Nope.*not available"):
        list(r.messages())
    assert list(r.messages(topics=["/other"])) == []
    path = foreign(tmp_path / "j.mcap", "std_msgs/msg/Int32", "json")
    with pytest.raises(BagReadError, match="message encoding 'json'"):
        list(BagReader(path).messages())
    path = foreign(tmp_path / "ok.mcap", "std_msgs/msg/Int32", "cdr")
    ((_, msg, _),) = list(BagReader(path).messages())
    assert msg.data == 7
