"""rosbag2-compatible MCAP bags: ``BagWriter`` and ``BagReader`` (CDR via ``rclpy.serialization``).

What a written file holds (the layout ``ros2 bag record -s mcap`` produces on Jazzy):

* MCAP header profile ``ros2``; chunked records (zstd, lz4 or uncompressed) with CRCs; message
  indexes and the full summary (schemas, channels, statistics, chunk/metadata indexes, summary
  offsets), so indexed readers (``rosbags``, ``ros2 bag``, Foxglove) open it directly.
* one schema per message type (its full definition text) and one channel per topic (encoding
  ``cdr``, QoS and type hash metadata), as ``msg_adapters.bag_schemas`` describes and builds them.
* a ``rosbag2`` metadata record with ``serialized_metadata`` (bag metadata YAML, version 9,
  ``ros_distro: jazzy``), written at close like rosbag2's ``update_metadata``.

The bag is a single ``.mcap`` file (play with ``ros2 bag play file.mcap``; ``rosbags`` reads it
with ``rosbags.rosbag2.Reader(file)`` / ``AnyReader([file])``).  It is written to
``<path>.part`` and renamed to ``path`` when closed without error; after an exception inside the
``with`` block the (complete, readable) file stays at ``<path>.part``.

Note: the CDR bytes of equal messages may differ (fastcdr leaves alignment padding unset), so
compare decoded values, never serialized bytes.

``BagReader`` reads the record stream front to back without needing the summary, so a truncated
or damaged file yields every message before the damage and then raises ``BagReadError`` (the
messages of a partially written chunk are lost with it; chunks hold ~``chunk_size`` bytes).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Dict, Iterable, Iterator, Optional, Tuple, Type, Union

import yaml
from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.records import Channel, Header, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from rclpy.serialization import deserialize_message, serialize_message

from .bag_schemas import (message_class, message_definition, offered_qos_yaml, qos_dict, split_type,
                          type_description_hash, type_string)

PathLike = Union[str, os.PathLike]

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
ROS_DISTRO = "jazzy"
METADATA_VERSION = 9
LIBRARY = "tgn_ros msg_adapters.bag"


class BagReadError(Exception):
    """A bag could not be read (fully): ``path`` and a ``reason`` a person can act on."""

    def __init__(self, path: PathLike, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


class BagNotFoundError(BagReadError, FileNotFoundError):
    """The bag file does not exist (also a ``FileNotFoundError``)."""


# ------------------------------------------------------------------------------ writer

_COMPRESSION = {None: CompressionType.NONE, "none": CompressionType.NONE,
                "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}


class BagWriter:
    """Write a rosbag2-compatible ``.mcap`` file (see module doc).

    >>> with BagWriter("out.mcap") as bag:
    ...     bag.add_topic("/objects", "visualization_msgs/msg/MarkerArray")
    ...     bag.write("/objects", msg, log_time_ns)
    """

    def __init__(self, path: PathLike, compression: Optional[str] = "zstd", chunk_size: int = 1 << 20):
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be 'zstd', 'lz4' or None, got {compression!r}")
        self.path = Path(path)
        self.part_path = self.path.with_name(self.path.name + ".part")
        self.definition_sources: Dict[str, str] = {}
        self._topics: Dict[str, dict] = {}
        self._schemas: Dict[str, int] = {}
        self._counts: Dict[str, int] = {}
        self._t0: Optional[int] = None
        self._t1: Optional[int] = None
        self._closed = False
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.part_path, "wb")
        self._mcap = Writer(self._file, chunk_size=int(chunk_size), compression=_COMPRESSION[compression],
                            enable_crcs=True)
        self._mcap.start(profile=PROFILE, library=LIBRARY)

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close(keep_part=exc_type is not None)

    def add_topic(self, topic: str, msg_type: str, qos_reliability: str = "reliable",
                  qos_durability: str = "volatile", qos_depth: int = 10) -> None:
        """Register ``topic`` with type ``pkg/msg/Type`` (adding the schema once per type)."""
        self._check_open()
        if topic in self._topics:
            if self._topics[topic]["type"] != msg_type:
                raise ValueError(f"topic {topic!r} already added with type {self._topics[topic]['type']}")
            return
        pkg, ns, name = split_type(msg_type)
        msg_type = f"{pkg}/{ns}/{name}"
        cls = message_class(msg_type)
        qos = qos_dict(qos_reliability, qos_durability, qos_depth)
        if msg_type not in self._schemas:
            text, source = message_definition(msg_type)
            self.definition_sources[msg_type] = source
            self._schemas[msg_type] = self._mcap.register_schema(msg_type, SCHEMA_ENCODING, text.encode("utf-8"))
        type_hash = type_description_hash(msg_type)
        channel = self._mcap.register_channel(
            topic, MESSAGE_ENCODING, self._schemas[msg_type],
            {"offered_qos_profiles": offered_qos_yaml(qos_reliability, qos_durability, qos_depth),
             "topic_type_hash": type_hash})
        self._topics[topic] = {"type": msg_type, "cls": cls, "channel": channel, "qos": qos, "hash": type_hash}
        self._counts[topic] = 0

    def write(self, topic: str, msg, log_time_ns: Optional[int] = None,
              publish_time_ns: Optional[int] = None) -> None:
        """Serialize ``msg`` (CDR) onto ``topic`` at ``log_time_ns`` (default: its header stamp).

        ``msg`` may also be the message already serialized (``bytes`` in CDR, e.g. what the node
        published with ``serialize_outputs``); it is stored as it is and the header stamp is
        read from the bytes when ``log_time_ns`` is not given.
        """
        self._check_open()
        info = self._topics.get(topic)
        if info is None:
            raise ValueError(f"topic {topic!r} was not added (call add_topic first)")
        if isinstance(msg, (bytes, bytearray, memoryview)):
            data = bytes(msg)
            if data[:4] not in (b"\x00\x01\x00\x00", b"\x00\x00\x00\x00"):
                raise ValueError(f"topic {topic!r}: bytes are not a CDR message (encapsulation header {data[:4]!r})")
            # the content is trusted (not decoded) unless the header stamp is needed
            msg = deserialize_message(data, info["cls"]) if log_time_ns is None else data
        else:
            data = None
        if not isinstance(msg, (bytes, info["cls"])):
            raise TypeError(f"topic {topic!r} carries {info['type']}, got {type(msg).__name__}")
        if log_time_ns is None:
            header = getattr(msg, "header", None)
            if header is None:
                raise ValueError(f"log_time_ns is required for {info['type']} (no header stamp)")
            log_time_ns = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
        log_time_ns = int(log_time_ns)
        if log_time_ns < 0:
            raise ValueError(f"log time must be >= 0 ns, got {log_time_ns}")
        publish = log_time_ns if publish_time_ns is None else int(publish_time_ns)
        self._counts[topic] += 1
        self._mcap.add_message(info["channel"], log_time=log_time_ns,
                               data=serialize_message(msg) if data is None else data,
                               publish_time=publish, sequence=self._counts[topic])
        self._t0 = log_time_ns if self._t0 is None else min(self._t0, log_time_ns)
        self._t1 = log_time_ns if self._t1 is None else max(self._t1, log_time_ns)

    @property
    def message_count(self) -> int:
        return sum(self._counts.values())

    def close(self, keep_part: bool = False) -> None:
        """Write the rosbag2 metadata record and the summary, close, and rename to ``path``."""
        if self._closed:
            return
        self._closed = True
        try:
            self._mcap.add_metadata("rosbag2", {"serialized_metadata": self._serialized_metadata()})
            self._mcap.finish()
        finally:
            self._file.close()
        if not keep_part:
            os.replace(self.part_path, self.path)

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"bag {self.path} is closed")

    def _serialized_metadata(self) -> str:
        start = self._t0 or 0
        duration = (self._t1 - self._t0) if self._t0 is not None else 0
        count = self.message_count
        meta = {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": t, "type": i["type"], "serialization_format": MESSAGE_ENCODING,
                                    "offered_qos_profiles": [i["qos"]], "type_description_hash": i["hash"]},
                 "message_count": self._counts[t]}
                for t, i in self._topics.items()],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.path.name],
            "files": [{"path": self.path.name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": count}],
            "custom_data": {},
            "ros_distro": ROS_DISTRO,
        }
        return yaml.safe_dump(meta, sort_keys=False, default_flow_style=False)


# ------------------------------------------------------------------------------ reader

class _StrictFile:
    """File wrapper for the MCAP stream reader: a short read is an ``EndOfFile`` (the reader
    itself only notices a read of zero bytes, and would parse a cut-off record)."""

    def __init__(self, f):
        self._f = f

    def read(self, n: int = -1) -> bytes:
        data = self._f.read(n)
        if n is not None and n > 0 and len(data) < n:
            raise EndOfFile()
        return data

    def tell(self) -> int:
        return self._f.tell()


def _reason(exc: BaseException, offset: int, size: int) -> str:
    at = f" at byte {offset}"
    if isinstance(exc, EndOfFile):
        if size == 0:
            return "file is empty (truncated before the MCAP header)"
        return f"file is truncated: it ends at byte {size}, inside the record starting{at}"
    if isinstance(exc, InvalidMagic):
        return "not an MCAP file or its end is missing (bad magic bytes)"
    if isinstance(exc, McapError):
        return f"corrupt MCAP data{at}: {exc}"
    return f"corrupt data{at}: {type(exc).__name__}: {exc}"


class BagReader:
    """Read a rosbag2 MCAP file written by ``BagWriter`` or ``ros2 bag record -s mcap``.

    ``messages()`` yields ``(topic, msg, log_time_ns)`` in file order; on a truncated or corrupt
    file it yields everything before the damage, then raises ``BagReadError``.
    """

    def __init__(self, path: PathLike):
        self.path = Path(path)
        if not self.path.exists():
            raise BagNotFoundError(self.path, "bag file does not exist")
        if not self.path.is_file():
            raise BagReadError(self.path, "not a file (pass the .mcap file, not a directory)")
        self.profile: Optional[str] = None

    def __enter__(self) -> "BagReader":
        return self

    def __exit__(self, *exc) -> None:
        return None

    def topics(self) -> Dict[str, str]:
        """Topic -> type (``pkg/msg/Type``) of every channel found (in a damaged file: before the damage)."""
        return {c.topic: t for c, t in self._channels().values()}

    def channel_metadata(self) -> Dict[str, Dict[str, str]]:
        """Topic -> channel metadata (``offered_qos_profiles``, ``topic_type_hash``)."""
        return {c.topic: dict(c.metadata) for c, _ in self._channels().values()}

    def _channels(self) -> Dict[int, Tuple[Channel, str]]:
        schemas: Dict[int, Schema] = {}
        channels: Dict[int, Tuple[Channel, str]] = {}
        try:
            for rec in self._records():
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel) and rec.id not in channels:
                    s = schemas.get(rec.schema_id)
                    channels[rec.id] = (rec, s.name if s else "")
        except BagReadError:
            pass  # topics() reports what it found; messages() raises
        return channels

    def _records(self) -> Iterator[object]:
        """Records in file order; any damage becomes ``BagReadError`` after the good prefix."""
        with open(self.path, "rb") as f:
            reader = StreamReader(_StrictFile(f), validate_crcs=True, record_size_limit=1 << 31)
            it = reader.records
            while True:
                offset = f.tell()
                try:
                    rec = next(it)
                except StopIteration:
                    return
                except Exception as exc:  # noqa: BLE001 - any damage is reported with the path
                    raise BagReadError(self.path, _reason(exc, offset, os.fstat(f.fileno()).st_size)) from exc
                if isinstance(rec, Header):
                    self.profile = rec.profile
                yield rec  # after the Footer the reader checks the closing magic, then stops

    def messages(self, topics: Optional[Iterable[str]] = None, raw: bool = False,
                 raw_topics: Iterable[str] = ()) -> Iterator[Tuple[str, object, int]]:
        """Yield ``(topic, msg, log_time_ns)``; ``raw=True`` yields the CDR bytes instead of ``msg``,
        ``raw_topics`` does so for those topics only."""
        wanted = None if topics is None else set(topics)
        raw_set = set(raw_topics)
        schemas: Dict[int, Schema] = {}
        channels: Dict[int, Channel] = {}
        classes: Dict[int, Type] = {}
        for rec in self._records():
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None:
                    raise BagReadError(self.path, f"message on unknown channel {rec.channel_id} "
                                       f"at log time {rec.log_time}")
                if wanted is not None and ch.topic not in wanted:
                    continue
                if raw or ch.topic in raw_set:
                    yield ch.topic, rec.data, rec.log_time
                    continue
                cls = classes.get(ch.id)
                if cls is None:
                    cls = classes[ch.id] = self._class_for(ch, schemas)
                try:
                    msg = deserialize_message(rec.data, cls)
                except Exception as exc:  # noqa: BLE001 - rclpy raises RMWError & co.
                    raise BagReadError(self.path, f"message on {ch.topic} at log time {rec.log_time} "
                                       f"does not deserialize as {type_string(cls)}: {exc}") from exc
                yield ch.topic, msg, rec.log_time

    def _class_for(self, ch: Channel, schemas: Dict[int, Schema]) -> Type:
        if ch.message_encoding != MESSAGE_ENCODING:
            raise BagReadError(self.path, f"topic {ch.topic} uses message encoding "
                               f"{ch.message_encoding!r}, only {MESSAGE_ENCODING!r} is supported")
        schema = schemas.get(ch.schema_id)
        if schema is None:
            raise BagReadError(self.path, f"topic {ch.topic} has no schema (id {ch.schema_id})")
        try:
            return message_class(schema.name)
        except (ImportError, ValueError) as exc:
            raise BagReadError(self.path, f"message type {schema.name!r} of topic {ch.topic} is not "
                               f"available in this install: {exc}") from exc
