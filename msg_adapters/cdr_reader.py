"""Reading CDR bytes without rclpy: ``CdrReader`` (bounds-checked little-endian XCDR1), the
``struct`` formats the readers share and light views with the attribute names of the ROS
messages they stand in for (``XYZ`` for Point / Vector3, ``Quat``, ``PoseView``, ``Stamp`` for
``builtin_interfaces/Time``), so the message decoders take them as they take messages.
"""
from __future__ import annotations

import collections
import struct

XYZ = collections.namedtuple("XYZ", "x y z")
Quat = collections.namedtuple("Quat", "x y z w")
PoseView = collections.namedtuple("PoseView", "position orientation")
Stamp = collections.namedtuple("Stamp", "sec nanosec")
U8 = struct.Struct("<B")
F32 = struct.Struct("<f")
U32 = struct.Struct("<I")
D3 = struct.Struct("<3d")
TIME = struct.Struct("<iI")


class CdrReader:
    """Bounds-checked little-endian XCDR1 reader (alignment relative to the byte after the header)."""

    __slots__ = ("data", "pos")

    def __init__(self, data: bytes) -> None:
        if len(data) < 4 or data[:2] != b"\x00\x01":
            raise ValueError("not little-endian plain CDR (encapsulation header is not 00 01)")
        self.data, self.pos = data, 4

    def take(self, n: int, align: int = 1) -> int:
        """Aligned start offset of the next ``n`` bytes (advances past them)."""
        start = self.pos + (-(self.pos - 4) % align)
        if start + n > len(self.data):
            raise ValueError(f"message ends at byte {len(self.data)}, {n} more bytes needed at {start}")
        self.pos = start + n
        return start

    def unpack(self, st: struct.Struct, align: int):
        return st.unpack_from(self.data, self.take(st.size, align))

    def u32(self) -> int:
        return U32.unpack_from(self.data, self.take(4, 4))[0]

    def string(self) -> str:
        """A CDR string (``uint32`` length with the terminating NUL, then the bytes)."""
        n = self.count(1)
        start = self.take(n)
        return self.data[start:start + n - 1].decode("utf-8") if n else ""

    def count(self, item_size: int) -> int:
        """A sequence length, checked against the bytes left (each item at least ``item_size``)."""
        n = self.u32()
        if n * item_size > len(self.data) - self.pos:
            raise ValueError(f"sequence of {n} items does not fit the {len(self.data) - self.pos} bytes left")
        return n


def header_stamp_ns(data: bytes) -> int:
    """Header stamp (ns) of a serialized message that starts with a ``std_msgs/Header``."""
    r = CdrReader(bytes(data[:12]))
    sec, nanosec = r.unpack(TIME, 4)
    return int(sec) * 1_000_000_000 + int(nanosec)
