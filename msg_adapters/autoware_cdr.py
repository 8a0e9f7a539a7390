"""Autoware ``TrackedObjects`` straight from CDR bytes (``decode_tracked_objects_cdr``): the fields
the node reads, unpacked with ``struct`` into light views that ``autoware.decode_views`` turns into
the same ``TrackedDecodeResult`` as a deserialised message (several times faster than rclpy's
deserialiser); bytes that do not parse are one counted ``bad_cdr`` drop.
"""
from __future__ import annotations

import collections
import struct
from typing import Optional

from .autoware import CarriedObject, TrackedDecodeResult, decode_views
from .cdr_reader import D3, F32, TIME, U8, XYZ, CdrReader, PoseView, Quat, Stamp

_Class = collections.namedtuple("_Class", "label probability")
_Polygon = collections.namedtuple("_Polygon", "points")
_ShapeView = collections.namedtuple("_ShapeView", "type footprint dimensions")
# pose, covariance, twist, covariance, acceleration, covariance: 127 float64 in a row
_F64_127 = struct.Struct("<127d")
_MIN_TRACKED_OBJECT = 16 + 4 + 4 + _F64_127.size + 2 + 1 + 4 + 24  # bytes of an object with empty sequences


def decode_tracked_objects_cdr(data: bytes, fixed_frame: str,
                               default_stamp: Optional[float] = None) -> TrackedDecodeResult:
    """Serialized ``TrackedObjects`` (what a ``raw=True`` subscription receives) -> the same
    observations as ``decode_tracked_objects``, with ``CarriedObject`` in ``tracked``; much
    faster than rclpy's conversion to message objects.  Bytes that are not a well-formed
    TrackedObjects drop the message (``bad_cdr``)."""
    try:
        r = CdrReader(bytes(data))
        sec, nanosec = r.unpack(TIME, 4)
        frame = r.string()
        views = []
        for _ in range(r.count(_MIN_TRACKED_OBJECT)):
            uuid_b = r.data[r.take(16):r.pos]
            (existence,) = r.unpack(F32, 4)
            classes = []
            for _ in range(r.count(8)):
                (label,) = r.unpack(U8, 1)
                (prob,) = r.unpack(F32, 4)
                classes.append((int(label), float(prob)))
            start = r.take(_F64_127.size, 8)
            kin = r.data[start:r.pos]
            v = _F64_127.unpack_from(r.data, start)
            flags = r.take(2)  # orientation_availability, is_stationary
            shape_type = r.data[r.take(1)]
            k = r.count(12)
            fp_start = r.take(12 * k, 4) if k else r.pos
            footprint = r.data[fp_start:fp_start + 12 * k]
            dims = r.unpack(D3, 8)
            pts = [XYZ(*xyz) for xyz in struct.iter_unpack("<3f", footprint)]
            shape = _ShapeView(shape_type, _Polygon(pts), XYZ(*dims))
            carried = CarriedObject(uuid_b, float(existence), tuple(classes), kin, int(shape_type), footprint,
                                    tuple(float(d) for d in dims), r.data[flags], bool(r.data[flags + 1]))
            views.append((uuid_b.hex(), PoseView(XYZ(*v[0:3]), Quat(*v[3:7])), XYZ(*v[43:46]), v[49], shape,
                          [_Class(l, p) for l, p in classes], carried))
    except (ValueError, UnicodeDecodeError, struct.error) as exc:
        res = TrackedDecodeResult()
        res.drop("bad_cdr", f"TrackedObjects bytes not decodable: {exc}")
        return res
    return decode_views(views, frame, Stamp(sec, nanosec), fixed_frame, default_stamp)
