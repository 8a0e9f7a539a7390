"""``msg_adapters.marker_cdr``: MarkerArray objects decoded from CDR bytes give what the
message decoder gives for the deserialised message (every Marker field filled, odd ones too)."""
from __future__ import annotations

import math
import time

from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CompressedImage
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray, MeshFile, UVCoordinate

from msg_adapters.lights import decode_marker_lights, encode_marker_lights
from msg_adapters.marker_cdr import decode_marker_lights_cdr, decode_marker_objects_cdr
from msg_adapters.objects import decode_marker_objects, encode_marker_objects
from tgn_ros.types import LightState, ObjectObservation


def _varied() -> MarkerArray:
    obs = [ObjectObservation(str(i), "car" if i % 2 else "truck", 7.5, 10.0 + i, -3.0 * i, 0.1 * i, 4.0 + i, 2.0)
           for i in range(6)]
    msg = encode_marker_objects(obs, 7.5, "map")
    m = msg.markers
    m[0].points = [Point(x=1.0, y=2.0, z=3.0), Point(x=-1.0)]
    m[0].colors = [ColorRGBA(r=0.5, a=1.0)] * 3
    m[1].text = "ünïcode text"
    m[1].texture_resource = "embedded://tex"
    m[1].texture = CompressedImage(format="png", data=bytes(range(13)))
    m[1].texture.header.frame_id = "cam"
    m[1].uv_coordinates = [UVCoordinate(u=0.25, v=0.75)] * 5
    m[2].mesh_resource = "embedded://mesh"
    m[2].mesh_file = MeshFile(filename="car.stl", data=bytes(7))
    m[2].mesh_use_embedded_materials = True
    m[2].type = Marker.MESH_RESOURCE
    m[3].lifetime = Duration(sec=2, nanosec=5)
    m[3].frame_locked = True
    m[4].pose.position.x = math.nan                  # dropped: non_finite
    m[5].header.stamp = Time()                      # zero stamp: the default
    msg.markers.append(Marker(action=Marker.DELETE, id=3, ns="car"))
    msg.markers.append(Marker(type=Marker.LINE_STRIP, id=40))  # dropped: unsupported_type
    msg.markers.append(Marker(action=Marker.DELETEALL))
    return msg


def test_cdr_decode_gives_the_message_decoders_result():
    for msg in (_varied(), MarkerArray(), encode_marker_objects([], 1.0, "map")):
        data = serialize_message(msg)
        ref = decode_marker_objects(msg, "map", default_stamp=3.0)
        got = decode_marker_objects_cdr(data, "map", default_stamp=3.0)
        assert got.items == ref.items and got.drops == ref.drops and got.warnings == ref.warnings
        assert got.stamp_ns == ref.stamp_ns
    assert decode_marker_objects_cdr(serialize_message(_varied()), "odom").drops["wrong_frame"] == 6


def test_cdr_light_decode_gives_the_message_decoders_result():
    msg = encode_marker_lights({1: LightState.RED, 2: LightState.GREEN, 5: LightState.YELLOW}, 4.0, "map")
    msg.markers[1].text = "PURPLE"                  # dropped: bad_light_text
    msg.markers.append(Marker(id=9, text="RED"))    # dropped: unknown_light_id
    msg.markers.append(Marker(id=1, action=Marker.DELETE))
    for m in (msg, MarkerArray()):
        ref = decode_marker_lights(m, {1, 2, 3, 5}, default_stamp=2.0)
        got = decode_marker_lights_cdr(serialize_message(m), {1, 2, 3, 5}, default_stamp=2.0)
        assert got.items == ref.items and got.drops == ref.drops and got.warnings == ref.warnings
    assert decode_marker_lights_cdr(b"\x00\x01\x00", {1}).drops == {"bad_cdr": 1}


def test_bytes_that_do_not_parse_are_one_bad_cdr_drop():
    data = serialize_message(_varied())
    for bad in (data[:-40], data[:3], b"\x00\x01\x00\x00\xff\xff\xff\x7f", b"\x00\x00" + data[2:]):
        res = decode_marker_objects_cdr(bad, "map")
        assert res.drops == {"bad_cdr": 1} and not res.items


def test_cdr_decode_is_faster_than_deserialising():
    from rclpy.serialization import deserialize_message

    obs = [ObjectObservation(str(i), "car", 5.0, float(i), 1.0, 0.0) for i in range(256)]
    data = serialize_message(encode_marker_objects(obs, 5.0, "map"))

    def best(fn, reps=5):  # the fastest of a few runs: what the code costs, not what the machine did meanwhile
        out = math.inf
        for _ in range(reps):
            t0 = time.perf_counter()
            fn()
            out = min(out, time.perf_counter() - t0)
        return out

    slow = best(lambda: decode_marker_objects(deserialize_message(data, MarkerArray), "map"))
    fast = best(lambda: decode_marker_objects_cdr(data, "map"))
    assert fast < 0.5 * slow, f"cdr {fast:.4f} s vs deserialise {slow:.4f} s"
