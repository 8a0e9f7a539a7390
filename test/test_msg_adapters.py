"""msg_adapters decoders/encoders with the real ROS message classes (no rclpy context needed)."""
import math

import numpy as np
import pytest
from node_helpers import small_predictions
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Quaternion
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from msg_adapters import stamps
from msg_adapters.lights import decode_marker_lights, encode_marker_lights
from msg_adapters.objects import (cdr_objects_stamp_ns, decode_marker_objects, decode_odometry,
                                  encode_marker_objects, encode_odometry)
from msg_adapters.outputs import (decode_trajectories, decode_trajectory_headings, encode_diagnostics,
                                  encode_interactions, encode_light_states, encode_markers,
                                  encode_trajectories, level_bytes)
from tgn_ros.predictions import Predictions
from tgn_ros.types import LightObservation, LightState, ObjectObservation, TrackEnd


def roundtrip(msg):
    """Through CDR, as a subscriber would receive it."""
    return deserialize_message(serialize_message(msg), type(msg))


# ------------------------------------------------------------------------------ stamps

@pytest.mark.parametrize("t, sec, nsec", [
    (0.0, 0, 0), (1.5, 1, 500_000_000), (-0.25, -1, 750_000_000), (-1.0, -1, 0),
    (2.9999999999, 3, 0),  # rounds up and carries into sec
    (1700000000.123456, 1700000000, 123456001),  # float64 resolution at epoch scale
])
def test_split_seconds(t, sec, nsec):
    s, n = stamps.split_seconds(t)
    assert s == sec and 0 <= n < 1_000_000_000
    assert abs(n - nsec) <= 300  # epoch floats hold ~240 ns
    assert abs(stamps.join_seconds(s, n) - t) < 1e-6


def test_stamp_helpers_exact_and_guarded():
    assert stamps.time_to_ns(stamps.ns_to_time(-1)) == -1
    tm = stamps.ns_to_time(-1)
    assert (tm.sec, tm.nanosec) == (-1, 999_999_999)
    assert stamps.seconds_to_ns(12.000000001) == 12_000_000_001
    assert stamps.ns_to_seconds(12_500_000_000) == 12.5
    assert stamps.from_time(stamps.to_time(42.25)) == 42.25
    d = stamps.to_duration(6.0)
    assert (d.sec, d.nanosec) == (6, 0)
    for bad in (math.nan, math.inf, 2.0 ** 31):
        with pytest.raises(ValueError):
            stamps.to_time(bad)


@pytest.mark.parametrize("yaw", [0.0, 0.5, math.pi / 2, -2.0, 3.1])
def test_yaw_quaternion(yaw):
    q = stamps.yaw_to_quaternion(yaw)
    assert stamps.quaternion_to_yaw(q) == pytest.approx(yaw)
    # a non-unit quaternion gives the same yaw
    q2 = Quaternion(x=0.0, y=0.0, z=3 * q.z, w=3 * q.w)
    assert stamps.quaternion_to_yaw(q2) == pytest.approx(yaw)


def test_yaw_hand_values():
    # 90 deg about z: (0, 0, sin 45, cos 45)
    assert stamps.quaternion_to_yaw(Quaternion(x=0.0, y=0.0, z=math.sqrt(0.5), w=math.sqrt(0.5))) == pytest.approx(math.pi / 2)
    # 180 deg about x (upside down, heading still +x) -> yaw 0
    assert stamps.quaternion_to_yaw(Quaternion(x=1.0, y=0.0, z=0.0, w=0.0)) == pytest.approx(0.0)
    with pytest.raises(ValueError):
        stamps.quaternion_to_yaw(Quaternion(x=0.0, y=0.0, z=0.0, w=0.0))


# ------------------------------------------------------------------------------ objects

def _obs(tid, x, y, yaw, cls="vehicle", stamp=10.5, **kw):
    return ObjectObservation(track_id=tid, object_class=cls, stamp=stamp, x=x, y=y, yaw=yaw, **kw)


def test_marker_objects_roundtrip():
    obs = [_obs("7", 10.0, -3.0, 0.3, length=4.2, width=1.9), _obs("12", -1.5, 2.0, -2.5, cls="bicycle",
                                                                     length=1.8, width=0.6)]
    msg = roundtrip(encode_marker_objects(obs, stamp=10.5, frame_id="map", ended=["3"]))
    assert [m.type for m in msg.markers] == [Marker.CUBE, Marker.CUBE, Marker.ARROW]
    assert [m.action for m in msg.markers] == [Marker.ADD, Marker.ADD, Marker.DELETE]
    res = decode_marker_objects(msg, "map")
    assert not res.drops and not res.warnings
    got = res.observations
    assert [o.track_id for o in got] == ["7", "12"]
    assert [o.object_class for o in got] == ["vehicle", "bicycle"]
    for a, b in zip(obs, got):
        assert (b.x, b.y, b.length, b.width, b.stamp) == pytest.approx((a.x, a.y, a.length, a.width, a.stamp))
        assert b.yaw == pytest.approx(a.yaw)
        assert b.vx is None and b.vy is None and b.frame_id == "map"
    assert res.ends == [TrackEnd("3", 10.5)]


def test_encode_marker_objects_rejects_non_int_id():
    with pytest.raises(ValueError, match="veh0"):
        encode_marker_objects([_obs("veh0", 0, 0, 0)], 1.0, "map")


def _marker(mid, x=1.0, y=2.0, frame="map", action=Marker.ADD, mtype=Marker.CUBE, stamp=(5, 0), q=None):
    m = Marker()
    m.header.frame_id = frame
    m.header.stamp = Time(sec=stamp[0], nanosec=stamp[1])
    m.ns, m.id, m.type, m.action = "vehicle", mid, mtype, action
    m.pose.position.x, m.pose.position.y = x, y
    if q is not None:
        m.pose.orientation = Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])
    m.scale.x, m.scale.y, m.scale.z = 4.0, 2.0, 1.5
    return m


def test_marker_objects_drops():
    arr = MarkerArray(markers=[
        _marker(1),                                   # good
        _marker(2, frame="odom"),                     # wrong frame
        _marker(3, action=1),                         # deprecated/unknown action
        _marker(4, action=7),                         # unknown action
        _marker(5, x=math.nan),                       # NaN position
        _marker(6, q=(0.0, 0.0, 0.0, 0.0)),           # zero quaternion
        _marker(7, q=(0.0, 0.0, math.nan, 1.0)),      # NaN quaternion
        _marker(8, mtype=Marker.TEXT_VIEW_FACING),    # a label, not an object
        _marker(1, x=9.0),                            # duplicate id
        _marker(9, stamp=(0, 0)),                     # zero stamp, no default
        _marker(10, frame="/map"),                    # leading slash accepted
    ])
    res = decode_marker_objects(roundtrip(arr), "map")
    assert res.drops == {"wrong_frame": 1, "unknown_action": 2, "non_finite": 2, "bad_quaternion": 1,
                         "unsupported_type": 1, "duplicate_id": 1, "zero_stamp": 1}
    assert [o.track_id for o in res.observations] == ["1", "10"]
    assert res.observations[0].x == 1.0  # the first marker with id 1 is kept
    assert len(res.warnings) == res.dropped
    assert any("(wrong_frame)" in w and "'odom'" in w for w in res.warnings)


def test_marker_objects_stamp_fallback_delete_all_and_default_size():
    m0 = _marker(1, stamp=(0, 0))
    m0.scale.x = 0.0  # invalid size -> default with a warning, not a drop
    delete_all = Marker(action=Marker.DELETEALL)  # empty frame, zero stamp
    res = decode_marker_objects(MarkerArray(markers=[delete_all, m0]), "map", default_stamp=99.0)
    assert not res.drops
    assert res.items[0] == TrackEnd(None, 99.0)
    o = res.items[1]
    assert o.stamp == 99.0 and (o.length, o.width) == (4.5, 1.8)
    assert any("scale" in w for w in res.warnings)
    # DELETE in another frame is rejected like an ADD
    res = decode_marker_objects(MarkerArray(markers=[_marker(4, frame="odom", action=Marker.DELETE)]), "map")
    assert res.drops == {"wrong_frame": 1} and not res.items


def test_marker_objects_delete_all_in_a_namespace_ends_only_that_class():
    # RViz: DELETEALL with an ns deletes that namespace only; here: the tracks of that class
    truck = _marker(2)
    truck.ns = "truck"
    ns_delete = Marker(action=Marker.DELETEALL)
    ns_delete.ns = "vehicle"
    arr = MarkerArray(markers=[_marker(1), truck, ns_delete, _marker(1, x=3.0), _marker(2)])
    res = decode_marker_objects(arr, "map", default_stamp=5.0)
    assert res.items[2] == TrackEnd(None, 5.0, object_class="vehicle")
    # id 1 was ended by the DELETEALL and may come back; id 2 (a truck) was not, so it is a duplicate
    assert [o.track_id for o in res.observations] == ["1", "2", "1"]
    assert res.drops == {"duplicate_id": 1}
    # a DELETE frees its id too; an empty-ns marker has class "unknown" for a DELETEALL's ns
    anon = _marker(3)
    anon.ns = ""
    unknown_delete = Marker(action=Marker.DELETEALL)
    unknown_delete.ns = "unknown"
    arr = MarkerArray(markers=[_marker(1), Marker(id=1, action=Marker.DELETE), _marker(1, x=3.0),
                               anon, unknown_delete, _marker(3)])
    res = decode_marker_objects(arr, "map", default_stamp=5.0)
    assert not res.drops and [o.track_id for o in res.observations] == ["1", "1", "3", "3"]
    assert res.items[4] == TrackEnd(None, 5.0, object_class="unknown")


def test_odometry_roundtrip_rotates_twist():
    # heading 90 deg, moving along +y of the map at 5 m/s: body twist is (5, 0)
    obs = _obs("ego", 3.0, 4.0, math.pi / 2, vx=0.0, vy=5.0, stamp=2.25)
    msg = roundtrip(encode_odometry(obs))
    assert msg.child_frame_id == "ego" and msg.header.frame_id == "map"
    assert msg.twist.twist.linear.x == pytest.approx(5.0) and msg.twist.twist.linear.y == pytest.approx(0.0)
    res = decode_odometry(msg, "map")
    assert not res.drops
    (o,) = res.items
    assert (o.x, o.y, o.yaw, o.vx, o.vy, o.stamp) == pytest.approx((3.0, 4.0, math.pi / 2, 0.0, 5.0, 2.25), abs=1e-9)
    assert o.object_class == "vehicle"


def test_odometry_hand_rotation_and_options():
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = "map", "17"
    msg.header.stamp = Time(sec=3, nanosec=0)
    msg.pose.pose.orientation = stamps.yaw_to_quaternion(math.pi / 4)
    msg.twist.twist.linear.x, msg.twist.twist.linear.y = 2.0, 0.0
    (o,) = decode_odometry(msg, "map").items
    assert (o.vx, o.vy) == pytest.approx((math.sqrt(2), math.sqrt(2)))
    (o,) = decode_odometry(msg, "map", twist_in_child_frame=False).items
    assert (o.vx, o.vy) == pytest.approx((2.0, 0.0))
    # unknown velocity survives the round trip as None
    unk = roundtrip(encode_odometry(_obs("5", 0.0, 0.0, 0.0)))
    (o,) = decode_odometry(unk, "map").items
    assert o.vx is None and o.vy is None


def test_odometry_drops():
    def odo(frame="map", child="1", x=0.0, q=(0.0, 0.0, 0.0, 1.0), stamp=(1, 0)):
        m = Odometry()
        m.header.frame_id, m.child_frame_id = frame, child
        m.header.stamp = Time(sec=stamp[0], nanosec=stamp[1])
        m.pose.pose.position.x = x
        m.pose.pose.orientation = Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])
        return m

    cases = [(odo(frame="odom"), "wrong_frame"), (odo(child=""), "no_child_frame"),
             (odo(x=math.inf), "non_finite"), (odo(q=(0.0, 0.0, 0.0, 0.0)), "bad_quaternion"),
             (odo(q=(math.nan, 0.0, 0.0, 1.0)), "non_finite"), (odo(stamp=(0, 0)), "zero_stamp")]
    for msg, reason in cases:
        res = decode_odometry(msg, "map")
        assert res.drops == {reason: 1} and not res.items, reason
    (o,) = decode_odometry(odo(stamp=(0, 0)), "map", default_stamp=7.0).items
    assert o.stamp == 7.0


# ------------------------------------------------------------------------------ lights

def test_lights_roundtrip_and_missing_unknown():
    states = {10: LightState.RED, 11: LightState.GREEN, 12: LightState.YELLOW}
    msg = roundtrip(encode_marker_lights(states, stamp=4.5, frame_id="map", positions={10: (1.0, 2.0)}))
    assert all(m.type == Marker.TEXT_VIEW_FACING for m in msg.markers)
    assert [m.text for m in msg.markers] == ["RED", "GREEN", "YELLOW"]
    assert msg.markers[0].color.r == 1.0 and msg.markers[1].color.g > 0.5
    res = decode_marker_lights(msg, {10, 11, 12, 13})
    assert not res.drops
    assert res.items == [LightObservation(10, LightState.RED, 4.5), LightObservation(11, LightState.GREEN, 4.5),
                         LightObservation(12, LightState.YELLOW, 4.5), LightObservation(13, LightState.UNKNOWN, 4.5)]


def test_lights_drops():
    def lm(lid, text, action=Marker.ADD):
        m = Marker(id=lid, text=text, action=action, type=Marker.TEXT_VIEW_FACING)
        m.header.stamp = Time(sec=8, nanosec=0)
        return m

    msg = MarkerArray(markers=[lm(1, " green "), lm(2, "blinking"), lm(99, "RED"), lm(3, "Red"),
                               lm(3, "GREEN"), lm(4, "RED", action=Marker.DELETE), lm(5, "RED", action=5)])
    res = decode_marker_lights(roundtrip(msg), {1, 2, 3, 4, 5, 6})
    assert res.drops == {"bad_light_text": 1, "unknown_light_id": 1, "duplicate_id": 1, "unknown_action": 1}
    got = {o.light_id: o.state for o in res.items}
    assert got == {1: LightState.GREEN, 2: LightState.UNKNOWN, 3: LightState.RED, 4: LightState.UNKNOWN,
                   5: LightState.UNKNOWN, 6: LightState.UNKNOWN}
    assert all(o.stamp == 8.0 for o in res.items)


def test_lights_empty_message_stamps():
    res = decode_marker_lights(MarkerArray(), {1, 2}, default_stamp=3.0)
    assert [(o.light_id, o.state, o.stamp) for o in res.items] == [(1, LightState.UNKNOWN, 3.0),
                                                                  (2, LightState.UNKNOWN, 3.0)]
    res = decode_marker_lights(MarkerArray(), {1})
    assert not res.items and res.warnings


# ------------------------------------------------------------------------------ outputs

def _pred():
    return small_predictions()


def test_trajectories_roundtrip_and_headings():
    pred = _pred()
    msg = roundtrip(encode_trajectories(pred))
    assert isinstance(msg, MultiDOFJointTrajectory)
    assert list(msg.joint_names) == ["a", "b"] and len(msg.points) == 4
    assert [stamps.from_time(p.time_from_start) for p in msg.points] == [0.5, 1.0, 1.5, 2.0]
    assert msg.points[2].velocities[1].linear.y == 2.0
    ids, pos, stamp = decode_trajectories(msg)
    assert ids == ["a", "b"] and stamp == 100.25
    np.testing.assert_allclose(pos, pred.positions)
    yaw = decode_trajectory_headings(msg)
    np.testing.assert_allclose(yaw[0], 0.0, atol=1e-12)
    # b stands still for two steps: backfilled with its first moving heading (+y)
    np.testing.assert_allclose(yaw[1], math.pi / 2)
    # with a current yaw, the standing steps keep it
    yaw = decode_trajectory_headings(encode_trajectories(pred, initial_yaw=[0.0, math.pi]))
    np.testing.assert_allclose(yaw[1], [math.pi, math.pi, math.pi / 2, math.pi / 2])


def test_trajectories_empty_and_bad_shapes():
    msg = roundtrip(encode_trajectories(Predictions.empty(5.0)))
    ids, pos, stamp = decode_trajectories(msg)
    assert ids == [] and pos.shape == (0, 0, 2) and stamp == 5.0
    bad = _pred()
    bad.actor_ids = ["a"]
    with pytest.raises(ValueError):
        encode_trajectories(bad)


def _values(status):
    return {kv.key: kv.value for kv in status.values}


def test_interactions_and_light_states():
    pred = _pred()
    msg = roundtrip(encode_interactions(pred))
    assert [s.name for s in msg.status] == ["a->b", "b->a", "element:7->a"]
    assert [s.message for s in msg.status] == ["GOING", "YIELDING", "IGNORING"]
    assert _values(msg.status[0]) == {"IGNORING": "0.1000", "GOING": "0.7000", "YIELDING": "0.2000"}
    assert all(s.level == b"\x00" for s in msg.status)
    msg = roundtrip(encode_light_states(pred))
    assert [s.name for s in msg.status] == ["light:7", "light:8"]
    # light 7 hidden -> model argmax GREEN; light 8 seen GREEN overrides the head's RED
    assert [s.message for s in msg.status] == ["GREEN", "GREEN"]
    v7, v8 = _values(msg.status[0]), _values(msg.status[1])
    assert v7 == {"RED": "0.1000", "YELLOW": "0.2000", "GREEN": "0.7000", "input": "UNKNOWN", "inferred": "true"}
    assert v8["inferred"] == "false" and v8["input"] == "GREEN"


def test_diagnostics_level_bytes():
    msg = encode_diagnostics("tgn: prediction", 1, "slow", {"actors": 3, "time.model": 0.0123456789,
                                                            "ok": True}, stamp=2.0)
    back = roundtrip(msg)
    assert isinstance(back, DiagnosticArray)
    (st,) = back.status
    assert st.level == DiagnosticStatus.WARN == b"\x01" and isinstance(st.level, bytes)
    assert _values(st) == {"actors": "3", "time.model": "0.0123457", "ok": "true"}
    assert level_bytes(3) == bytes([3])
    with pytest.raises(ValueError):
        level_bytes(4)


def test_markers():
    pred = _pred()
    msg = roundtrip(encode_markers(pred, element_positions={7: (0.0, 10.0), 8: (20.0, 0.0)},
                                   actor_positions={"a": (0.0, 0.0)}))
    first = msg.markers[0]
    assert first.action == Marker.DELETEALL
    by_ns = {}
    for m in msg.markers[1:]:
        by_ns.setdefault(m.ns, []).append(m)
    paths = by_ns["tgn/paths"]
    assert [m.type for m in paths] == [Marker.LINE_STRIP] * 2
    assert len(paths[0].points) == 5 and (paths[0].points[0].x, paths[0].points[0].y) == (0.0, 0.0)
    assert len(paths[1].points) == 4  # no current position for b
    arrows = by_ns["tgn/interactions"]  # the IGNORING element edge is left out
    assert [m.type for m in arrows] == [Marker.ARROW] * 2
    going, yielding = arrows
    assert going.color.g > 0.5 and going.color.r == 0.0
    assert yielding.color.r > 0.5 and yielding.color.g == 0.0
    # a -> b: from a's current position to b's first predicted position
    assert [(p.x, p.y) for p in going.points] == [(0.0, 0.0), (5.0, 0.0)]
    texts = by_ns["tgn/lights"]
    assert [(m.id, m.text, m.type) for m in texts] == [(7, "GREEN?", Marker.TEXT_VIEW_FACING),
                                                       (8, "GREEN", Marker.TEXT_VIEW_FACING)]
    assert (texts[0].pose.position.x, texts[0].pose.position.y) == (0.0, 10.0)
    # without map positions lights are left out, empty predictions still clear RViz
    msg = encode_markers(Predictions.empty(1.0))
    assert [m.action for m in msg.markers] == [Marker.DELETEALL]


def test_diagnostic_values_read_one_status_of_an_array():
    from msg_adapters.cdr_reader import header_stamp_ns
    from msg_adapters.output_readers import diagnostic_values

    msg = encode_diagnostics("tgn_node: prediction", 1, "cycle took 600 ms", {"time.total": 0.6, "cycles": 3},
                             12.25)
    msg.status.insert(0, DiagnosticStatus(name="other"))
    back = deserialize_message(serialize_message(msg), DiagnosticArray)
    assert diagnostic_values(back, "tgn_node: prediction") == (12_250_000_000, 1, "cycle took 600 ms",
                                                               {"time.total": "0.6", "cycles": "3"})
    assert diagnostic_values(back, "tgn_node_2: prediction") is None
    assert header_stamp_ns(serialize_message(msg)) == 12_250_000_000


def test_cdr_objects_stamp_of_marker_array_bytes():
    """The first marker's header stamp, read from the bytes; None for an empty array; ValueError
    for bytes that are not CDR."""
    obs = [ObjectObservation("7", "car", 12.25, 1.0, 2.0, 0.0)]
    data = serialize_message(encode_marker_objects(obs, 12.25, "map"))
    assert cdr_objects_stamp_ns(data) == 12_250_000_000
    assert cdr_objects_stamp_ns(serialize_message(MarkerArray())) is None
    with pytest.raises(ValueError):
        cdr_objects_stamp_ns(b"\x07\x01\x00\x00")
