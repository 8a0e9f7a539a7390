"""What a rosbag2 MCAP bag says about its types: type names, schema texts, RIHS01 hashes and the
channels' QoS metadata (``msg_adapters.bag`` writes them).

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

Deadline, lifespan and liveliness lease are recorded as ``RMW_DURATION_INFINITE``
(``sec: 9223372036, nsec: 854775807``), what rosbag2 stores for publishers with default QoS.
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
from typing import List, Optional, Tuple, Type

import yaml
from rosidl_parser import definition as idl

DELIMITER = "=" * 80 + "\n"
# rmw's RMW_DURATION_INFINITE as rosbag2 records it for publishers with default QoS
_INFINITE = {"sec": 9223372036, "nsec": 854775807}
_RELIABILITY = ("reliable", "best_effort")
_DURABILITY = ("volatile", "transient_local")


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
    if isinstance(t, idl.Array):
        return f"{_idl_type_to_msg(t.value_type)}[{t.size}]"
    if isinstance(t, idl.BoundedSequence):
        return f"{_idl_type_to_msg(t.value_type)}[<={t.maximum_size}]"
    if isinstance(t, idl.UnboundedSequence):
        return f"{_idl_type_to_msg(t.value_type)}[]"
    if isinstance(t, idl.BoundedString):
        return f"string<={t.maximum_size}"
    if isinstance(t, idl.UnboundedString):
        return "string"
    if isinstance(t, idl.BoundedWString):
        return f"wstring<={t.maximum_size}"
    if isinstance(t, idl.UnboundedWString):
        return "wstring"
    if isinstance(t, idl.NamespacedType):
        return f"{t.namespaces[0]}/{t.name}"
    if isinstance(t, idl.BasicType):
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
    return yaml.safe_dump([qos_dict(reliability, durability, depth)], sort_keys=False,
                          default_flow_style=False).rstrip("\n")


def qos_dict(reliability: str, durability: str, depth: int) -> dict:
    """One offered QoS profile with rosbag2's keys; ``ValueError`` for an unknown policy name."""
    if reliability not in _RELIABILITY:
        raise ValueError(f"qos reliability must be one of {_RELIABILITY}, got {reliability!r}")
    if durability not in _DURABILITY:
        raise ValueError(f"qos durability must be one of {_DURABILITY}, got {durability!r}")
    return {"history": "keep_last", "depth": int(depth), "reliability": reliability,
            "durability": durability, "deadline": dict(_INFINITE), "lifespan": dict(_INFINITE),
            "liveliness": "automatic", "liveliness_lease_duration": dict(_INFINITE),
            "avoid_ros_namespace_conventions": False}

