"""XCDR1 building blocks for serializing ROS messages with numpy: ``CdrWriter``, position-independent
blobs of strings and headers, and the ``visualization_msgs/Marker`` layout (``append_marker``),
shared by the output serializers (``msg_adapters.cdr``, ``msg_adapters.autoware_outputs``) and the
objects input serializer (``msg_adapters.input_cdr``).

Wire format (what rmw_fastrtps writes and rclpy's ``serialize_message`` returns): a 4-byte
encapsulation header ``00 01 00 00`` (CDR, little endian), then XCDR1 plain CDR: every primitive
aligned to its own size (1, 4, 8) counted from the byte after the header; ``string`` = uint32
length incl. the NUL, the UTF-8 bytes, NUL; ``sequence<T>`` = uint32 count, then the elements (an
empty sequence adds no padding); nested messages are their fields in order, no extra alignment.
Padding bytes are written as zeros (rclpy leaves them uninitialised; readers ignore them).
"""
from __future__ import annotations

import struct
from typing import Sequence, Tuple

import numpy as np

from .stamps import split_seconds

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE, options 0
PAD = (b"", b"\x00", b"\x00\x00", b"\x00\x00\x00", b"\x00" * 4, b"\x00" * 5, b"\x00" * 6, b"\x00" * 7)
U32 = struct.Struct("<I")
TIME = struct.Struct("<iI")


class CdrWriter:
    """Little-endian XCDR1 writer into one ``bytearray`` (starts with the encapsulation header).

    Alignment is relative to the byte after the header (``offset``).  ``raw`` appends bytes built
    elsewhere; the caller guarantees they were laid out for the current alignment.
    """

    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray(ENCAPSULATION)

    @property
    def offset(self) -> int:
        return len(self.buf) - 4

    def align(self, n: int) -> None:
        pad = -(len(self.buf) - 4) % n
        if pad:
            self.buf += PAD[pad]

    def octet(self, v: int) -> None:
        self.buf.append(v)

    def boolean(self, v: bool) -> None:
        self.buf.append(1 if v else 0)

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += U32.pack(v)

    def time(self, t: float) -> None:
        """``builtin_interfaces/Time`` or ``Duration`` (int32 sec, uint32 nanosec) from float seconds."""
        self.align(4)
        self.buf += TIME.pack(*split_seconds(t))

    def string(self, s) -> None:
        """``str`` (UTF-8) or ``bytes`` as a CDR string."""
        b = s.encode("utf-8") if isinstance(s, str) else bytes(s)
        self.align(4)
        self.buf += U32.pack(len(b) + 1)
        self.buf += b
        self.buf.append(0)

    def strings(self, items: Sequence) -> None:
        """``sequence<string>``."""
        self.u32(len(items))
        for s in items:
            self.string(s)

    def packed(self, st: struct.Struct, align: int, *values) -> None:
        """Fixed-layout fields in one ``struct.Struct`` (``<``, no implicit padding) at ``align``."""
        self.align(align)
        self.buf += st.pack(*values)

    def array(self, arr: np.ndarray, dtype: str = "<f8") -> None:
        """Elements of a sequence / nested structs: ``arr`` as contiguous ``dtype`` bytes,
        aligned to the item size (nothing written and no padding for an empty array)."""
        a = np.ascontiguousarray(arr, dtype=dtype)
        if a.size:
            self.align(a.dtype.itemsize)
            self.buf += a.tobytes()

    def raw(self, b: bytes) -> None:
        self.buf += b

    def getvalue(self) -> bytes:
        return bytes(self.buf)


def string_blob(b: bytes) -> bytes:
    """CDR string starting at a 4-aligned offset, padded to a multiple of 4 (position-independent)."""
    return U32.pack(len(b) + 1) + b + PAD[1 + (-(len(b) + 1)) % 4]


def header_blob(stamp: float, frame_id: str) -> bytes:
    """``std_msgs/Header`` at a 4-aligned offset, padded to a multiple of 4."""
    return TIME.pack(*split_seconds(stamp)) + string_blob(str(frame_id).encode("utf-8"))


# ------------------------------------------------------------------------------ RViz Marker layout

# id, type, action (int32); pose (7 float64: position, orientation); scale (3 float64);
# color (4 float32); lifetime (int32 sec, uint32 nanosec); frame_locked (bool).  The pose is
# 8-aligned: 4 bytes of padding when the ints start 8-aligned, none when they start at 4 mod 8.
_MARKER_FIXED = {0: struct.Struct("<iii4x7d3d4fiI?"), 4: struct.Struct("<iii7d3d4fiI?")}
# after frame_locked (offset 1 mod 8): pad to 4, then points count (its elements are 8-aligned)
# colors (empty), texture_resource "", texture (Header 0 s 0 ns "", format "", data []), uv_coordinates []
_MARKER_MID = U32.pack(0) + string_blob(b"") + TIME.pack(0, 0) + string_blob(b"") + string_blob(b"") \
    + U32.pack(0) + U32.pack(0)
# after text (4-aligned): mesh_resource "", mesh_file (filename "", data []), mesh_use_embedded_materials
_MARKER_END = string_blob(b"") + string_blob(b"") + U32.pack(0) + b"\x00"


def append_marker(buf: bytearray, header: bytes, ns: bytes, mid: int, mtype: int, action: int,
                   pose: Tuple[float, ...], scale: Tuple[float, float, float], rgba: Tuple[float, ...],
                   n_points: int, points: bytes, text: bytes) -> None:
    """Append one Marker (``header`` / ``ns`` / ``text`` from ``header_blob`` / ``string_blob``)."""
    pad = -(len(buf) - 4) % 4
    if pad:
        buf += PAD[pad]
    buf += header
    buf += ns
    buf += _MARKER_FIXED[(len(buf) - 4) % 8].pack(mid, mtype, action, *pose, *scale, *rgba, 0, 0, False)
    buf += b"\x00\x00\x00"
    buf += U32.pack(n_points)
    buf += points
    buf += _MARKER_MID
    buf += text
    buf += _MARKER_END
