"""MarkerArray objects and light states straight from CDR bytes (``decode_marker_objects_cdr``,
``decode_marker_lights_cdr``).

The fields ``objects.decode_marker_objects`` and ``lights.decode_marker_lights`` read (header, ns,
id, type, action, pose, scale, text) are unpacked with ``struct`` into light views; the other
``visualization_msgs/Marker`` fields are skipped by their lengths. The message decoders then give
the same ``DecodeResult`` as for a deserialised message, without rclpy building a message object
for every field under the interpreter lock. Bytes that do not parse are one counted ``bad_cdr``
drop.

Wire layout of one Marker (Jazzy, XCDR1, alignment relative to the byte after the 4-byte
encapsulation header): Header (int32 sec, uint32 nanosec, string frame_id), string ns, int32 id,
type, action, Pose (7 float64), Vector3 scale (3 float64), ColorRGBA (4 float32), Duration
lifetime (int32, uint32), bool frame_locked, Point[] points (3 float64 each), ColorRGBA[] colors,
string texture_resource, CompressedImage texture (Header, string format, uint8[] data),
UVCoordinate[] uv_coordinates (2 float32 each), string text, string mesh_resource, MeshFile
mesh_file (string filename, uint8[] data), bool mesh_use_embedded_materials.
"""
from __future__ import annotations

import collections
import struct
from typing import Optional, Set

from .cdr_reader import TIME, XYZ, CdrReader, PoseView, Quat, Stamp
from .lights import decode_marker_lights
from .objects import DecodeResult, decode_marker_objects

_Header = collections.namedtuple("_Header", "stamp frame_id")
_MarkerView = collections.namedtuple("_MarkerView", "header ns id type action pose scale text")
_ArrayView = collections.namedtuple("_ArrayView", "markers")

_ID_TYPE_ACTION = struct.Struct("<3i")
_POSE_SCALE = struct.Struct("<10d")
_MIN_MARKER = 8 + 4 + 4 + 12 + 80 + 16 + 8 + 1  # bytes of a marker before its first sequence


def _skip_sequence(r: CdrReader, item_size: int, align: int) -> None:
    n = r.count(item_size)
    if n:
        r.take(n * item_size, align)


def _marker(r: CdrReader) -> _MarkerView:
    sec, nanosec = r.unpack(TIME, 4)
    header = _Header(Stamp(sec, nanosec), r.string())
    ns = r.string()
    mid, mtype, action = r.unpack(_ID_TYPE_ACTION, 4)
    v = r.unpack(_POSE_SCALE, 8)
    r.take(16, 4)          # color
    r.take(8, 4)           # lifetime
    r.take(1)              # frame_locked
    _skip_sequence(r, 24, 8)   # points
    _skip_sequence(r, 16, 4)   # colors
    r.string()             # texture_resource
    r.take(8, 4)           # texture.header.stamp
    r.string()             # texture.header.frame_id
    r.string()             # texture.format
    _skip_sequence(r, 1, 1)    # texture.data
    _skip_sequence(r, 8, 4)    # uv_coordinates
    text = r.string()
    r.string()             # mesh_resource
    r.string()             # mesh_file.filename
    _skip_sequence(r, 1, 1)    # mesh_file.data
    r.take(1)              # mesh_use_embedded_materials
    return _MarkerView(header, ns, mid, mtype, action, PoseView(XYZ(*v[0:3]), Quat(*v[3:7])), XYZ(*v[7:10]), text)


def _markers(data: bytes) -> _ArrayView:
    """The markers of serialized ``MarkerArray`` bytes (ValueError / UnicodeDecodeError /
    struct.error when they do not parse)."""
    r = CdrReader(bytes(data))
    return _ArrayView([_marker(r) for _ in range(r.count(_MIN_MARKER))])


def decode_marker_objects_cdr(data: bytes, fixed_frame: str, default_stamp: Optional[float] = None) -> DecodeResult:
    """Serialized ``MarkerArray`` (what a ``raw=True`` subscription receives) -> the same result
    as ``decode_marker_objects`` of the deserialised message; bytes that are not a well-formed
    MarkerArray drop the message (``bad_cdr``)."""
    try:
        markers = _markers(data)
    except (ValueError, UnicodeDecodeError, struct.error) as exc:
        return _bad_cdr(exc)
    return decode_marker_objects(markers, fixed_frame, default_stamp)


def decode_marker_lights_cdr(data: bytes, known_light_ids: Set[int],
                             default_stamp: Optional[float] = None) -> DecodeResult:
    """Serialized light-state ``MarkerArray`` -> the same result as ``decode_marker_lights`` of
    the deserialised message; bytes that do not parse drop the message (``bad_cdr``)."""
    try:
        markers = _markers(data)
    except (ValueError, UnicodeDecodeError, struct.error) as exc:
        return _bad_cdr(exc)
    return decode_marker_lights(markers, known_light_ids, default_stamp)


def _bad_cdr(exc: Exception) -> DecodeResult:
    res = DecodeResult()
    res.drop("bad_cdr", f"MarkerArray bytes not decodable: {exc}")
    return res
