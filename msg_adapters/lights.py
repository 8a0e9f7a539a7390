"""Traffic-light states: ``visualization_msgs/MarkerArray`` of text markers <-> ``LightObservation``.

Input convention: one marker per map traffic light, ``marker.id`` = the light's element id in the
map, ``marker.text`` = ``RED`` / ``YELLOW`` / ``GREEN`` / ``UNKNOWN`` (case-insensitive, surrounding
spaces ignored).  The marker type and pose are not used (any type carrying ``text`` works; the
encoder writes TEXT_VIEW_FACING).  A DELETE marker says the light is not visible -> UNKNOWN.

Every light of the map is reported in every message: lights the message lacks, or whose marker was
dropped (bad text, duplicate), come back as ``LightObservation(UNKNOWN)`` at the message stamp, so
a hidden light is explicit rather than silently keeping an old state.  The message stamp is the
latest non-zero marker stamp, else ``default_stamp``; an empty message without ``default_stamp``
yields nothing (a warning says so).

Drop reasons: ``bad_light_text``, ``unknown_light_id``, ``unknown_action``, ``duplicate_id``.
"""
from __future__ import annotations

from typing import Dict, Mapping, Optional, Set, Tuple

from geometry_msgs.msg import Point, Pose, Vector3
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from tgn_ros.types import LightObservation, LightState

from .objects import DecodeResult
from .stamps import from_time, is_zero_time, to_time

LIGHT_COLOURS = {
    LightState.RED: (1.0, 0.0, 0.0),
    LightState.YELLOW: (1.0, 0.85, 0.0),
    LightState.GREEN: (0.0, 0.9, 0.0),
    LightState.UNKNOWN: (0.6, 0.6, 0.6),
}


def decode_marker_lights(msg: MarkerArray, known_light_ids: Set[int],
                         default_stamp: Optional[float] = None) -> DecodeResult:
    """MarkerArray of light states -> one ``LightObservation`` per known light (see module doc)."""
    res = DecodeResult()
    known = {int(i) for i in known_light_ids}
    stamps = [from_time(m.header.stamp) for m in msg.markers if not is_zero_time(m.header.stamp)]
    msg_stamp = max(stamps) if stamps else (None if default_stamp is None else float(default_stamp))
    if msg_stamp is None:
        if msg.markers or known:
            res.warn("light message has no stamp (all marker stamps zero) and no default stamp; ignored")
        return res
    states: Dict[int, Tuple[LightState, float]] = {}
    for k, m in enumerate(msg.markers):
        what = f"light marker[{k}] id {m.id}"
        stamp = msg_stamp if is_zero_time(m.header.stamp) else from_time(m.header.stamp)
        if m.action == Marker.DELETEALL:
            continue  # every light not listed becomes UNKNOWN anyway
        if m.action not in (Marker.ADD, Marker.DELETE):
            res.drop("unknown_action", f"{what}: action {m.action} is not ADD, DELETE or DELETEALL")
            continue
        if m.id not in known:
            res.drop("unknown_light_id", f"{what}: the map has no traffic light with this id")
            continue
        if m.action == Marker.DELETE:
            state = LightState.UNKNOWN
        else:
            try:
                state = LightState.parse(m.text)
            except ValueError:
                res.drop("bad_light_text", f"{what}: text {m.text!r} is not RED, YELLOW, GREEN or UNKNOWN")
                continue
        if m.id in states:
            res.drop("duplicate_id", f"{what}: light already reported in this message; first one kept")
            continue
        states[m.id] = (state, stamp)
    for lid in sorted(known):
        state, stamp = states.get(lid, (LightState.UNKNOWN, msg_stamp))
        res.items.append(LightObservation(lid, state, stamp))
    return res


def encode_marker_lights(states: Mapping[int, LightState], stamp: float, frame_id: str,
                         positions: Optional[Mapping[int, Tuple[float, float]]] = None,
                         ns: str = "traffic_lights") -> MarkerArray:
    """Light states -> MarkerArray of TEXT_VIEW_FACING markers (text = state name, colour by state).

    ``positions`` (light id -> map x, y) places the text for RViz; without it markers sit at the
    origin (the decoder ignores poses).
    """
    out = MarkerArray()
    header = Header(stamp=to_time(stamp), frame_id=frame_id)
    for lid in sorted(states):
        state = LightState(states[lid])
        x, y = (positions or {}).get(lid, (0.0, 0.0))
        r, g, b = LIGHT_COLOURS[state]
        out.markers.append(Marker(
            header=header, ns=ns, id=int(lid), type=Marker.TEXT_VIEW_FACING, action=Marker.ADD,
            pose=Pose(position=Point(x=float(x), y=float(y), z=3.0)),
            scale=Vector3(x=0.0, y=0.0, z=1.5), color=ColorRGBA(r=r, g=g, b=b, a=1.0),
            text=state.name))
    return out
