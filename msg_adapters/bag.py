"""rosbag2-compatible MCAP bags: ``BagWriter`` and ``BagReader`` (CDR via ``rclpy.serialization``).

What a written file holds (the layout ``ros2 bag record -s mcap`` produces on Jazzy):

* MCAP header profile ``ros2``; chunked records (zstd, lz4 or uncompressed) with CRCs; message
  indexes and the full summary (schemas, channels, statistics, chunk/metadata indexes, summary
  offsets), so indexed readers (``rosbags``, ``ros2 bag``, Foxglove) open it directly.
* one schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``, data = the full
  definition text as rosbag2's ``MessageDefinitionCache`` builds it: the type's ``.msg`` text, then
  for each dependency (depth first, each once, dependencies of a file in sorted order) ``"\\n"``,
  a line of 80 ``=``, ``MSG: pkg/Type`` and that type's ``.msg`` text.  The ``.msg`` files are read
  from ``share/<pkg>/msg/`` of the install (``AMENT_PREFIX_PATH`` prefixes, ``sys.prefix``, and the
  prefix the Python package lives in; the PyPI Jazzy wheels install them under the venv).  Only
  when a ``.msg`` file is missing the text is generated from the message class's introspection
  (``SLOT_TYPES``): field types and names, no constants, defaults or comments (enough for every
  CDR reader; ``BagWriter.definition_sources`` says which was used per type).  Either way the
  definitions reproduce the installed types' RIHS01 hashes (checked in ``test/test_bag.py``).
* one channel per topic: message encoding ``cdr``; metadata ``offered_qos_profiles`` (the Jazzy /
  metadata v9 YAML list: history/depth/reliability/durability/deadline/lifespan/liveliness/
  liveliness_lease_duration/avoid_ros_namespace_conventions, policy names as strings) and
  ``topic_type_hash`` (RIHS01 from the installed type description, empty if unknown).
* a ``rosbag2`` metadata record with ``serialized_metadata`` (bag metadata YAML, version 9,
  ``ros_distro: jazzy``), written at close like rosbag2's ``update_metadata``.

The bag is a single ``.mcap`` file (play with ``ros2 bag play file.mcap``; ``rosbags`` reads it
with ``rosbags.rosbag2.Reader(file)`` / ``AnyReader([file])``).  It is written to
``<path>.part`` and renamed to ``path`` when closed without error; after an exception inside the
``with`` block the (complete, readable) file stays at ``<path>.part``.

Deadline, lifespan and liveliness lease are recorded as ``RMW_DURATION_INFINITE``
(``sec: 9223372036, nsec: 854775807``), what rosbag2 stores for publishers with default QoS.
Note: the CDR bytes of equal messages may differ (fastcdr leaves alignment padding unset), so
compare decoded values, never serialized bytes.

``BagReader`` reads the record stream front to back without needing the summary, so a truncated
or damaged file yields every message before the damage and then raises ``BagReadError`` (the
messages of a partially written chunk are lost with it; chunks hold ~``chunk_size`` bytes).
"""
from __future__ import annotations

import importlib
import importlib.util
import json
import os
import re
import sys
from functools import lru_cache
from pathlib import Path
from typing import Dict, Iterable, Iterator, List, Optional, Tuple, Type, Union

import yaml
from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.records import Channel, Header, Message, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer
from rclpy.serialization import deserialize_message, serialize_message

PathLike = Union[str, os.PathLike]

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
ROS_DISTRO = "jazzy"
METADATA_VERSION = 9
LIBRARY = "tgn_ros msg_adapters.bag"
DELIMITER = "=" * 80 + "\n"
# rmw's RMW_DURATION_INFINITE as rosbag2 records it for publishers with default QoS
_INFINITE = {"sec": 9223372036, "nsec": 854775807}
_RELIABILITY = ("reliable", "best_effort")
_DURABILITY = ("volatile", "transient_local")


class BagReadError(Exception):
    """A bag could not be read (fully): ``path`` and a ``reason`` a person can act on."""

    def __init__(self, path: PathLike, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


class BagNotFoundError(BagReadError, FileNotFoundError):
    """The bag file does not exist (also a ``FileNotFoundError``)."""


# ------------------------------------------------------------------------------ types

_TYPE_RE = re.compile(r"^([a-zA-Z][a-zA-Z0-9_]*)/(?:(msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)$")


def split_type(type_str: str) -> Tuple[str, str, str]:
    """``pkg/msg/Type`` or ``pkg/Type`` -> ``(pkg, "msg", Type)``; ``ValueError`` otherwise."""
    m = _TYPE_RE.match(type_str)
    if not m:
        raise ValueError(f"not a ROS message type name: {type_str!r} (expected pkg/msg/Type)")
    return m.group(1), m.group(2) or "msg", m.group(3)


def type_string(msg_or_cls) -> str:
    """Message instance or class -> ``pkg/msg/Type``."""
    cls = msg_or_cls if isinstance(msg_or_cls, type) else type(msg_or_cls)
    parts = cls.__module__.split(".")
    if len(parts) < 2 or not hasattr(cls, "get_fields_and_field_types"):
        raise TypeError(f"{cls!r} is not a generated ROS message class")
    return f"{parts[0]}/{parts[1]}/{cls.__name__}"


@lru_cache(maxsize=None)
def message_class(type_str: str) -> Type:
    """``pkg/msg/Type`` -> the installed message class (``ImportError`` / ``ValueError``)."""
    pkg, ns, name = split_type(type_str)
    module = importlib.import_module(f"{pkg}.{ns}")
    try:
        return getattr(module, name)
    except AttributeError:
        raise ImportError(f"package {pkg} has no message {name}") from None


# ------------------------------------------------------------------------------ definitions

_FIELD_TYPE_RE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                         "uint16", "int32", "uint32", "int64", "uint64", "string", "wstring"})


def _share_dirs(pkg: str) -> List[Path]:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    try:
        spec = importlib.util.find_spec(pkg)
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.origin:
        # <prefix>/lib/pythonX.Y/site-packages/<pkg>/__init__.py
        parents = Path(spec.origin).resolve().parents
        if len(parents) > 4:
            prefixes.append(str(parents[4]))
    out, seen = [], set()
    for p in prefixes:
        d = Path(p) / "share" / pkg
        if d not in seen:
            seen.add(d)
            out.append(d)
    return out


@lru_cache(maxsize=None)
def _msg_file_text(pkg: str, ns: str, name: str) -> Optional[str]:
    for d in _share_dirs(pkg):
        f = d / ns / f"{name}.msg"
        if f.is_file():
            return f.read_text(encoding="utf-8")
    return None


def _msg_dependencies(text: str, pkg: str) -> List[str]:
    deps = set()
    for m in _FIELD_TYPE_RE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if "/" in t else f"{pkg}/{t}")
    return sorted(deps)


_BASIC = {"boolean": "bool", "octet": "byte", "float": "float32", "double": "float64",
          "char": "uint8", "wchar": "uint16"}


def _idl_type_to_msg(t) -> str:
    from rosidl_parser import definition as d  # only for the introspection fallback

    if isinstance(t, d.Array):
        return f"{_idl_type_to_msg(t.value_type)}[{t.size}]"
    if isinstance(t, d.BoundedSequence):
        return f"{_idl_type_to_msg(t.value_type)}[<={t.maximum_size}]"
    if isinstance(t, d.UnboundedSequence):
        return f"{_idl_type_to_msg(t.value_type)}[]"
    if isinstance(t, d.BoundedString):
        return f"string<={t.maximum_size}"
    if isinstance(t, d.UnboundedString):
        return "string"
    if isinstance(t, d.BoundedWString):
        return f"wstring<={t.maximum_size}"
    if isinstance(t, d.UnboundedWString):
        return "wstring"
    if isinstance(t, d.NamespacedType):
        return f"{t.namespaces[0]}/{t.name}"
    if isinstance(t, d.BasicType):
        return _BASIC.get(t.typename, t.typename)
    raise TypeError(f"unsupported field type {t!r}")


def _introspection_text(type_str: str) -> str:
    cls = message_class(type_str)
    names = list(cls.get_fields_and_field_types().keys())
    return "".join(f"{_idl_type_to_msg(t)} {n}\n" for t, n in zip(cls.SLOT_TYPES, names))


def _spec_text(type_name: str, prefer_files: bool) -> Tuple[str, str]:
    pkg, ns, name = split_type(type_name)
    text = _msg_file_text(pkg, ns, name) if prefer_files else None
    if text is not None:
        return text, "msg_files"
    return _introspection_text(f"{pkg}/{ns}/{name}"), "introspection"


def message_definition(type_str: str, prefer_files: bool = True) -> Tuple[str, str]:
    """Full ``ros2msg`` definition of ``type_str`` (rosbag2 layout) and its source.

    Returns ``(text, source)`` with source ``"msg_files"`` when every definition came from an
    installed ``.msg`` file, else ``"introspection"`` (at least one was generated).
    """
    seen = set()
    sources = set()

    def append(type_name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"definition of {type_str} nests too deeply")
        text, src = _spec_text(type_name, prefer_files)
        sources.add(src)
        pkg = split_type(type_name)[0]
        out = text
        for dep in _msg_dependencies(text, pkg):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + DELIMITER + f"MSG: {dep}\n" + append(dep, depth - 1)
        return out

    text = append(type_str, 50)
    return text, ("introspection" if "introspection" in sources else "msg_files")


@lru_cache(maxsize=None)
def type_description_hash(type_str: str) -> str:
    """RIHS01 hash of ``type_str`` from the installed ``share/<pkg>/msg/<Type>.json`` ('' if absent)."""
    pkg, ns, name = split_type(type_str)
    full = f"{pkg}/{ns}/{name}"
    for d in _share_dirs(pkg):
        f = d / ns / f"{name}.json"
        if f.is_file():
            try:
                for h in json.loads(f.read_text(encoding="utf-8")).get("type_hashes", []):
                    if h.get("type_name") == full:
                        return str(h.get("hash_string", ""))
            except (OSError, ValueError):
                return ""
    return ""


def offered_qos_yaml(reliability: str = "reliable", durability: str = "volatile", depth: int = 10) -> str:
    """``offered_qos_profiles`` channel metadata as rosbag2 (Jazzy, metadata v9) writes it."""
    return yaml.safe_dump([_qos_dict(reliability, durability, depth)], sort_keys=False,
                          default_flow_style=False).rstrip("\n")


def _qos_dict(reliability: str, durability: str, depth: int) -> dict:
    if reliability not in _RELIABILITY:
        raise ValueError(f"qos reliability must be one of {_RELIABILITY}, got {reliability!r}")
    if durability not in _DURABILITY:
        raise ValueError(f"qos durability must be one of {_DURABILITY}, got {durability!r}")
    return {"history": "keep_last", "depth": int(depth), "reliability": reliability,
            "durability": durability, "deadline": dict(_INFINITE), "lifespan": dict(_INFINITE),
            "liveliness": "automatic", "liveliness_lease_duration": dict(_INFINITE),
            "avoid_ros_namespace_conventions": False}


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
        qos = _qos_dict(qos_reliability, qos_durability, qos_depth)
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

    def messages(self, topics: Optional[Iterable[str]] = None, raw: bool = False
                 ) -> Iterator[Tuple[str, object, int]]:
        """Yield ``(topic, msg, log_time_ns)``; ``raw=True`` yields the CDR bytes instead of ``msg``."""
        wanted = None if topics is None else set(topics)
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
                if raw:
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
