"""The objects input (MarkerArray) straight to serialized CDR bytes, for a sender that has to keep
up with a high-rate input of many objects (the latency probe of ``tgn bench-latency``).

``serialize_marker_objects(observations, stamp, frame_id, ended=())`` holds the content of
``msg_adapters.objects.encode_marker_objects`` (the reference):

    deserialize_message(serialize_marker_objects(...), MarkerArray)
        == roundtrip(encode_marker_objects(...))

(``test/test_cdr.py``), built with ``msg_adapters.cdr_writer``'s Marker layout in a few microseconds per
marker instead of rclpy message objects and ``serialize_message``.
"""
from __future__ import annotations

import math
from typing import Iterable, Sequence

from tgn_ros.types import ObjectObservation

from .cdr_writer import U32, CdrWriter, append_marker, header_blob, string_blob
from .objects import CLASS_COLOURS, OBJECT_HEIGHT

_CUBE, _ADD, _DELETE = 1, 0, 2  # visualization_msgs/Marker type / action
_NO_POSE = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)


def serialize_marker_objects(observations: Sequence[ObjectObservation], stamp: float, frame_id: str,
                             ended: Iterable[str] = ()) -> bytes:
    """Serialized MarkerArray of ``encode_marker_objects(observations, stamp, frame_id, ended)``
    (CUBE markers, then a DELETE marker per ended id; ``ValueError`` for a non-integer id)."""
    header = header_blob(stamp, frame_id)
    empty = string_blob(b"")
    w = CdrWriter()
    buf = w.buf
    buf += b"\x00\x00\x00\x00"  # marker count, filled in at the end
    n = 0
    ns_blobs = {}
    for obs in observations:
        try:
            mid = int(obs.track_id)
        except ValueError:
            raise ValueError(f"track id {obs.track_id!r} is not an integer; Marker.id is int32") from None
        ns = ns_blobs.get(obs.object_class)
        if ns is None:
            ns = ns_blobs[obs.object_class] = string_blob(str(obs.object_class).encode("utf-8"))
        r, g, b = CLASS_COLOURS.get(obs.object_class, (0.7, 0.7, 0.7))
        yaw = float(obs.yaw)
        if not math.isfinite(yaw):
            raise ValueError(f"yaw must be finite, got {yaw!r}")
        pose = (float(obs.x), float(obs.y), 0.5 * OBJECT_HEIGHT, 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))
        append_marker(buf, header, ns, mid, _CUBE, _ADD, pose,
                      (float(obs.length), float(obs.width), OBJECT_HEIGHT), (r, g, b, 0.8), 0, b"", empty)
        n += 1
    for tid in ended:
        try:
            mid = int(tid)
        except ValueError:
            raise ValueError(f"ended track id {tid!r} is not an integer; Marker.id is int32") from None
        append_marker(buf, header, empty, mid, 0, _DELETE, _NO_POSE, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), 0,
                      b"", empty)
        n += 1
    buf[4:8] = U32.pack(n)
    return bytes(buf)
