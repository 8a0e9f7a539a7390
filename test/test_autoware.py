"""msg_adapters.autoware: TrackedObjects / TrafficLightGroupArray decoders, the recorders' encoders,
PredictedObjects (object encoder and the CDR fast path agree), all through real CDR round trips."""
import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from msg_adapters.autoware import (CLASS_NAMES, TrackedObjects, TrafficLightGroupArray, decode_tracked_objects,
                                   decode_traffic_light_groups, encode_tracked_objects, encode_traffic_light_groups,
                                   group_state, track_uuid, tracked_object, uuid_hex)
from msg_adapters.autoware_outputs import (PredictedObjects, encode_predicted_objects, live_objects,
                                           predicted_path_arrays, remember_objects, serialize_predicted_objects)
from tgn_ros.predictions import Predictions
from tgn_ros.types import LightState, ObjectObservation, TrackEnd


def roundtrip(msg):
    return deserialize_message(serialize_message(msg), type(msg))


def obs(tid="7", cls="vehicle", x=1.0, y=2.0, yaw=0.3, vx=3.0, vy=1.0, length=4.0, width=2.0, stamp=5.0):
    return ObjectObservation(tid, cls, stamp, x, y, yaw, length, width, vx, vy)


# ------------------------------------------------------------------------------ ids
def test_track_uuid_keeps_hex_ids_and_names_others_stably():
    hexid = "00112233445566778899aabbccddeeff"
    assert track_uuid(hexid) == bytes.fromhex(hexid)
    assert track_uuid("12") == track_uuid("12") != track_uuid("13")
    assert len(track_uuid("12")) == 16
    o = tracked_object(obs("12"))
    assert uuid_hex(o.object_id) == track_uuid("12").hex()


# ------------------------------------------------------------------------------ TrackedObjects
def test_tracked_objects_round_trip_to_the_same_observations():
    src = [obs("7", "vehicle", vx=3.0, vy=1.0), obs("8", "pedestrian", x=-4.0, yaw=-2.0, vx=None, vy=None,
                                                     length=0.6, width=0.5)]
    msg = roundtrip(encode_tracked_objects(src, 5.0, "map"))
    res = decode_tracked_objects(msg, "map")
    assert not res.drops and not res.warnings
    a, b = res.observations
    assert a.track_id == track_uuid("7").hex() and a.object_class == "car" and a.stamp == 5.0
    assert (a.x, a.y, a.yaw, a.length, a.width) == pytest.approx((1.0, 2.0, 0.3, 4.0, 2.0))
    assert (a.vx, a.vy) == pytest.approx((3.0, 1.0))  # body-frame twist back in the map frame
    assert b.object_class == "pedestrian" and b.vx is None and b.vy is None
    assert set(res.tracked) == {a.track_id, b.track_id}
    assert res.tracked[a.track_id].existence_probability == pytest.approx(1.0)


def _tracked_msg(frame="map", stamp=5.0):
    return roundtrip(encode_tracked_objects([obs("7")], stamp, frame))


def test_twist_in_the_object_frame_is_rotated_into_the_map_frame():
    msg = _tracked_msg()
    o = msg.objects[0]
    o.kinematics.pose_with_covariance.pose.orientation.z = math.sin(0.5 * math.pi / 2)
    o.kinematics.pose_with_covariance.pose.orientation.w = math.cos(0.5 * math.pi / 2)
    o.kinematics.twist_with_covariance.twist.linear.x = 5.0  # forward while facing +y
    o.kinematics.twist_with_covariance.twist.linear.y = 0.0
    (ob,) = decode_tracked_objects(msg, "map").observations
    assert ob.yaw == pytest.approx(math.pi / 2)
    assert (ob.vx, ob.vy) == pytest.approx((0.0, 5.0), abs=1e-12)


def test_classification_and_shapes():
    from autoware_perception_msgs.msg import ObjectClassification, Shape
    from geometry_msgs.msg import Point32

    msg = _tracked_msg()
    o = msg.objects[0]
    o.classification = [ObjectClassification(label=ObjectClassification.CAR, probability=0.3),
                        ObjectClassification(label=ObjectClassification.BUS, probability=0.6),
                        ObjectClassification(label=ObjectClassification.PEDESTRIAN, probability=float("nan"))]
    assert decode_tracked_objects(msg, "map").observations[0].object_class == "bus"
    o.classification = []
    assert decode_tracked_objects(msg, "map").observations[0].object_class == "unknown"
    o.shape.type = Shape.CYLINDER
    o.shape.dimensions.x, o.shape.dimensions.y = 0.8, 0.0
    ob = decode_tracked_objects(msg, "map").observations[0]
    assert (ob.length, ob.width) == pytest.approx((0.8, 0.8))
    o.shape.type = Shape.POLYGON
    o.shape.footprint.points = [Point32(x=-2.0, y=-1.0), Point32(x=2.5, y=-1.0), Point32(x=2.5, y=1.0),
                                Point32(x=-2.0, y=1.0)]
    ob = decode_tracked_objects(msg, "map").observations[0]
    assert (ob.length, ob.width) == pytest.approx((4.5, 2.0))
    o.shape.type = Shape.BOUNDING_BOX
    o.shape.dimensions.x = -1.0
    res = decode_tracked_objects(msg, "map")
    assert (res.observations[0].length, res.observations[0].width) == (4.5, 1.8) and res.warnings
    assert CLASS_NAMES[ObjectClassification.MOTORCYCLE] == "motorcycle"


def test_bad_tracked_objects_are_dropped_and_counted():
    assert decode_tracked_objects(_tracked_msg(frame="base_link"), "map").drops == {"wrong_frame": 1}
    assert decode_tracked_objects(_tracked_msg(frame="/map"), "map").observations
    zero = _tracked_msg(stamp=0.0)
    assert decode_tracked_objects(zero, "map").drops == {"zero_stamp": 1}
    assert decode_tracked_objects(zero, "map", default_stamp=9.0).observations[0].stamp == 9.0

    msg = roundtrip(encode_tracked_objects([obs("7"), obs("7", x=50.0), obs("8"), obs("9")], 5.0, "map"))
    msg.objects[2].kinematics.pose_with_covariance.pose.position.x = float("nan")
    q = msg.objects[3].kinematics.pose_with_covariance.pose.orientation
    q.x = q.y = q.z = q.w = 0.0
    res = decode_tracked_objects(msg, "map")
    assert res.drops == {"duplicate_id": 1, "non_finite": 1, "bad_quaternion": 1}
    assert [o.x for o in res.observations] == [1.0]

    msg = _tracked_msg()
    msg.objects[0].kinematics.twist_with_covariance.twist.linear.x = float("inf")
    res = decode_tracked_objects(msg, "map")
    assert res.observations[0].vx is None and "NaN/inf" in res.warnings[0]


def test_remembered_objects_follow_observations_ends_and_age():
    objects = {}
    res = decode_tracked_objects(roundtrip(encode_tracked_objects([obs("7"), obs("8")], 5.0, "map")), "map")
    remember_objects(objects, res.items, res.tracked)
    assert set(objects) == {track_uuid("7").hex(), track_uuid("8").hex()}
    assert all(item is res.tracked[t] for t, (_, item) in objects.items())
    remember_objects(objects, [obs("m1", stamp=5.5)], {})
    remember_objects(objects, [TrackEnd(track_uuid("8").hex(), 5.6)], {})
    assert set(live_objects(objects, 5.9, max_age=1.0)) == {track_uuid("7").hex(), "m1"}
    assert set(live_objects(objects, 5.9, max_age=0.5)) == {"m1"}  # pruned in place
    assert set(objects) == {"m1"}
    remember_objects(objects, [TrackEnd(None, 6.3, object_class="pedestrian")], {})
    assert set(objects) == {"m1"}
    remember_objects(objects, [TrackEnd(None, 6.3)], {})
    assert objects == {}


def test_remembered_objects_keep_only_live_tracks_and_are_capped():
    objects = {}
    remember_objects(objects, [obs("a", stamp=5.0), obs("b", stamp=5.1), obs("c", stamp=5.2)], {}, max_tracks=2)
    assert set(objects) == {"b", "c"}  # the oldest made room
    remember_objects(objects, [obs("b", stamp=5.3)], {}, max_tracks=2)  # a known track takes no room
    assert set(objects) == {"b", "c"} and objects["b"][0] == 5.3
    # the history buffer's live tracks decide: "c" expired there (or was stamped in the future)
    assert set(live_objects(objects, 5.4, max_age=1.0, live=["b", "x"])) == {"b"}
    assert set(objects) == {"b"}


# ------------------------------------------------------------------------------ TrafficLightGroupArray
def _element(color, shape=1, status=2, confidence=1.0):
    from autoware_perception_msgs.msg import TrafficLightElement

    return TrafficLightElement(color=color, shape=shape, status=status, confidence=confidence)


def test_group_state_rules():
    from autoware_perception_msgs.msg import TrafficLightElement as E

    assert group_state([_element(E.RED), _element(E.GREEN, shape=E.LEFT_ARROW)]) == LightState.RED
    assert group_state([_element(E.GREEN, shape=E.LEFT_ARROW, confidence=0.9)]) == LightState.GREEN
    assert group_state([_element(E.AMBER, confidence=0.4), _element(E.RED, confidence=0.8)]) == LightState.RED
    assert group_state([_element(E.AMBER, confidence=0.4)], min_confidence=0.5) == LightState.UNKNOWN
    assert group_state([_element(E.GREEN, status=E.SOLID_OFF)]) == LightState.UNKNOWN
    assert group_state([_element(E.WHITE)]) == LightState.UNKNOWN
    assert group_state([_element(E.AMBER, status=E.FLASHING)]) == LightState.YELLOW
    assert group_state([_element(E.GREEN, confidence=float("nan"))]) == LightState.UNKNOWN
    assert group_state([]) == LightState.UNKNOWN


def test_traffic_light_groups_round_trip_and_report_every_map_light():
    states = {3: LightState.RED, 4: LightState.UNKNOWN, 5: LightState.YELLOW, 6: LightState.GREEN}
    msg = roundtrip(encode_traffic_light_groups(states, 7.5))
    res = decode_traffic_light_groups(msg, {3, 4, 5, 6, 9})
    assert not res.drops
    assert {l.light_id: l.state for l in res.lights} == {**states, 9: LightState.UNKNOWN}
    assert {l.stamp for l in res.lights} == {7.5}


def test_bad_traffic_light_groups_are_dropped_and_counted():
    from autoware_perception_msgs.msg import TrafficLightElement as E, TrafficLightGroup

    msg = roundtrip(encode_traffic_light_groups({3: LightState.RED, 77: LightState.GREEN}, 7.5))
    msg.traffic_light_groups.append(TrafficLightGroup(traffic_light_group_id=3, elements=[_element(E.GREEN)]))
    msg.traffic_light_groups[0].elements[0].confidence = 0.2
    res = decode_traffic_light_groups(msg, {3}, min_confidence=0.5)
    assert res.drops == {"unknown_light_id": 1, "duplicate_id": 1}
    assert [(l.light_id, l.state) for l in res.lights] == [(3, LightState.UNKNOWN)]  # low confidence
    zero = roundtrip(encode_traffic_light_groups({3: LightState.RED}, 0.0))
    assert decode_traffic_light_groups(zero, {3}).items == [] and decode_traffic_light_groups(zero, {3}).warnings
    assert decode_traffic_light_groups(zero, {3}, default_stamp=2.0).lights[0].stamp == 2.0


# ------------------------------------------------------------------------------ PredictedObjects
def _predictions(ids, T=12, seed=0):
    rng = np.random.default_rng(seed)
    A = len(ids)
    vel = rng.normal(0.0, 3.0, (A, T, 2))
    pos = np.cumsum(vel * 0.5, axis=1) + rng.normal(0.0, 20.0, (A, 1, 2))
    return Predictions(42.5, "map", 0.5, list(ids), pos, vel, [], [], np.zeros((0, 3)), [], np.zeros((0, 3)), [])


def test_paths_start_at_the_current_pose_and_face_along_the_path():
    pred = _predictions(["a", "b"], T=4)
    pred.positions[0] = [[1.0, 0.0], [2.0, 0.0], [2.0, 0.05], [2.0, 1.0]]  # the third step is short
    paths, yaw, valid = predicted_path_arrays(pred, {"a": (0.0, 0.0, 0.7)})
    assert paths.shape == (2, 5, 2) and valid.all()
    assert paths[0].tolist() == [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 0.05], [2.0, 1.0]]
    assert yaw[0] == pytest.approx([0.7, 0.0, 0.0, 0.0, math.pi / 2])
    # "b" without a current pose starts at its first predicted position, facing its first segment
    assert paths[1, 0].tolist() == paths[1, 1].tolist()
    d = pred.positions[1, 1] - pred.positions[1, 0]
    assert yaw[1, 0] == pytest.approx(math.atan2(d[1], d[0]))


def _objects_for(ids):
    from autoware_perception_msgs.msg import ObjectClassification, Shape
    from geometry_msgs.msg import Point32

    objects = {}
    for k, tid in enumerate(ids):
        o = tracked_object(obs(tid, "vehicle", x=float(k), vx=1.0 + k, vy=0.0))
        o.existence_probability = 0.8
        o.classification.append(ObjectClassification(label=ObjectClassification.TRUCK, probability=0.25))
        o.kinematics.pose_with_covariance.covariance = np.arange(36, dtype=float)
        o.kinematics.acceleration_with_covariance.accel.linear.x = 0.5
        objects[uuid_hex(o.object_id)] = o
    poly = tracked_object(obs("poly", "pedestrian", vx=None, vy=None))
    poly.shape.type = Shape.POLYGON
    poly.shape.footprint.points = [Point32(x=0.1, y=0.2, z=0.0), Point32(x=-0.3, y=0.2, z=0.0),
                                   Point32(x=0.0, y=-0.4, z=0.0)]
    objects[uuid_hex(poly.object_id)] = poly
    objects["obs"] = obs("obs", "bicycle", vx=None, vy=None)  # a non-Autoware input's observation
    return objects


def test_predicted_objects_carry_the_tracked_objects_and_hold_13_pose_paths():
    objects = _objects_for(["7", "8"])
    ids = list(objects)[:2] + ["obs"]
    pred = _predictions(ids)
    pred.positions[1, 5, 0] = float("nan")  # this actor gets no path
    current = {ids[0]: (0.5, -0.5, 0.25)}
    msg = roundtrip(encode_predicted_objects(pred, objects, current))
    assert msg.header.frame_id == "map" and (msg.header.stamp.sec, msg.header.stamp.nanosec) == (42, 500_000_000)
    got = {uuid_hex(o.object_id): o for o in msg.objects}
    hexed = [t if len(t) == 32 else track_uuid(t).hex() for t in ids]
    assert list(got) == hexed + [list(objects)[2]]  # predicted first, then the other tracked objects
    first = got[ids[0]]
    (path,) = first.kinematics.predicted_paths
    assert len(path.path) == 13 and path.confidence == pytest.approx(1.0)
    assert (path.time_step.sec, path.time_step.nanosec) == (0, 500_000_000)
    xy = np.array([[p.position.x, p.position.y] for p in path.path])
    assert xy[0].tolist() == [0.5, -0.5]
    np.testing.assert_allclose(xy[1:], pred.positions[0])
    assert first.existence_probability == pytest.approx(0.8)
    assert [(c.label, round(c.probability, 3)) for c in first.classification] == [(1, 1.0), (2, 0.25)]
    assert list(first.kinematics.initial_pose_with_covariance.covariance) == list(range(36))
    assert first.kinematics.initial_acceleration_with_covariance.accel.linear.x == 0.5
    assert first.kinematics.initial_twist_with_covariance.twist.linear.x == pytest.approx(math.cos(0.3))  # object frame
    assert got[ids[1]].kinematics.predicted_paths == []  # non-finite prediction: no path
    assert len(got[track_uuid("obs").hex()].kinematics.predicted_paths) == 1
    other = got[list(objects)[2]]
    assert other.kinematics.predicted_paths == [] and len(other.shape.footprint.points) == 3
    for o in msg.objects:
        for p in o.kinematics.predicted_paths:
            for pose in p.path:
                assert all(math.isfinite(v) for v in (pose.position.x, pose.position.y, pose.orientation.z,
                                                      pose.orientation.w))


@pytest.mark.parametrize("n,seed", [(0, 0), (3, 1), (17, 2)])
def test_serialized_predicted_objects_equal_the_message_objects(n, seed):
    objects = _objects_for([str(k) for k in range(n)])
    ids = [t for t in objects if t != "obs"][: max(0, n - 1)] + ["obs", "no_tracked_object"]
    pred = _predictions(ids, seed=seed)
    current = {t: (1.0 * k, 2.0, 0.1 * k) for k, t in enumerate(ids[::2])}
    data = serialize_predicted_objects(pred, objects, current)
    ref = roundtrip(encode_predicted_objects(pred, objects, current))
    got = deserialize_message(data, PredictedObjects)
    assert got == ref
    assert len(got.objects) == len(set(ids) | set(objects))


def test_predicted_objects_hold_every_mode_of_a_k_mode_model_most_likely_first():
    """K = 3 modes per actor (``Predictions.mode_positions`` / ``mode_probs``): through
    ``every_object`` each object has its 3 paths (CDR bytes = message objects), confidences
    summing to 1 in descending order, the first path the most likely; an actor the kinematic
    fallback replaced (probabilities 1, 0, 0) has one path of confidence 1."""
    objects = _objects_for(["7", "8"])
    ids = list(objects)[:2] + ["obs"]
    pred = _predictions(ids, seed=4)
    rng = np.random.default_rng(4)
    modes = pred.positions[:, None] + rng.normal(0.0, 2.0, (3, 3, 1, 2)) * np.arange(1, 13)[None, None, :, None] / 12
    modes[:, 0] = pred.positions
    pred.mode_positions = modes
    pred.mode_probs = np.array([[0.5, 0.3, 0.2], [0.6, 0.25, 0.15], [1.0, 0.0, 0.0]])
    every = pred.every_object()
    current = {ids[0]: (0.5, -0.5, 0.25)}
    data = serialize_predicted_objects(every, objects, current)
    got_msg = deserialize_message(data, PredictedObjects)
    assert got_msg == roundtrip(encode_predicted_objects(every, objects, current))
    got = {uuid_hex(o.object_id): o for o in got_msg.objects}
    for a, tid in enumerate(ids):
        paths = got[tid if len(tid) == 32 else track_uuid(tid).hex()].kinematics.predicted_paths
        want = [c for c in pred.mode_probs[a] if c > 0]
        assert [p.confidence for p in paths] == pytest.approx(want)
        assert sum(p.confidence for p in paths) == pytest.approx(1.0)
        for k, path in enumerate(paths):
            assert len(path.path) == 13
            xy = np.array([[q.position.x, q.position.y] for q in path.path[1:]])
            np.testing.assert_allclose(xy, modes[a, k])
    assert len(got[track_uuid("obs").hex()].kinematics.predicted_paths) == 1


def test_message_types_are_the_autoware_ones():
    from msg_adapters.bag_schemas import type_string

    assert type_string(PredictedObjects) == "autoware_perception_msgs/msg/PredictedObjects"
    assert type_string(TrackedObjects) == "autoware_perception_msgs/msg/TrackedObjects"
    assert type_string(TrafficLightGroupArray) == "autoware_perception_msgs/msg/TrafficLightGroupArray"


# ------------------------------------------------------------------------------ TrackedObjects from CDR bytes
def _varied_tracked_msg():
    """Polygon footprint, several classifications, unknown twist, a NaN pose, a duplicate UUID."""
    from autoware_perception_msgs.msg import ObjectClassification, Shape
    from geometry_msgs.msg import Point32

    objects = _objects_for(["1", "2", "3"])
    msg = encode_tracked_objects([obs("4", vx=None, vy=None), obs("5")], 12.25, "map")
    msg.objects += [o for o in objects.values() if not isinstance(o, ObjectObservation)]
    msg.objects[1].kinematics.pose_with_covariance.pose.position.y = float("nan")
    msg.objects[2].classification.append(ObjectClassification(label=ObjectClassification.BUS, probability=0.9))
    msg.objects[3].shape = Shape(type=Shape.POLYGON, footprint=msg.objects[-1].shape.footprint)
    msg.objects[3].shape.footprint.points.append(Point32(x=1.5, y=-0.25, z=0.125))
    msg.objects.append(msg.objects[2])  # duplicate UUID
    return msg


def test_cdr_decoder_gives_the_message_decoders_result():
    from msg_adapters.autoware import CarriedObject
    from msg_adapters.autoware_cdr import decode_tracked_objects_cdr

    for msg in (_varied_tracked_msg(), _tracked_msg(), _tracked_msg(frame="odom"), _tracked_msg(stamp=0.0),
                TrackedObjects()):
        data = serialize_message(msg)
        ref = decode_tracked_objects(roundtrip(msg), "map", default_stamp=3.0)
        got = decode_tracked_objects_cdr(data, "map", default_stamp=3.0)
        assert got.items == ref.items and got.drops == ref.drops and got.warnings == ref.warnings
        assert set(got.tracked) == set(ref.tracked)
        for tid, carried in got.tracked.items():
            assert isinstance(carried, CarriedObject)
            assert roundtrip(carried.to_message()) == ref.tracked[tid]
    msg = _varied_tracked_msg()
    got = decode_tracked_objects_cdr(serialize_message(msg), "map")
    assert got.drops == {"non_finite": 1, "duplicate_id": 1} and len(got.observations) == 5


def test_predicted_objects_from_cdr_decoded_objects_are_the_same_bytes():
    from msg_adapters.autoware_cdr import decode_tracked_objects_cdr

    msg = _varied_tracked_msg()
    by_msg = decode_tracked_objects(roundtrip(msg), "map")
    by_cdr = decode_tracked_objects_cdr(serialize_message(msg), "map")
    ids = [o.track_id for o in by_msg.observations][:3]
    pred = _predictions(ids, seed=3)
    current = {ids[0]: (0.0, 1.0, 2.0)}
    data = serialize_predicted_objects(pred, by_cdr.tracked, current)
    assert data == serialize_predicted_objects(pred, by_msg.tracked, current)
    assert deserialize_message(data, PredictedObjects) == roundtrip(encode_predicted_objects(pred, by_cdr.tracked,
                                                                                             current))


def test_malformed_cdr_is_dropped_not_raised():
    import struct

    from msg_adapters.autoware_cdr import decode_tracked_objects_cdr

    data = serialize_message(_varied_tracked_msg())
    for bad in (data[:-5], data[:40], b"", b"\x00\x00\x00\x00" + data[4:],
                data[:20] + struct.pack("<I", 10 ** 9) + data[24:]):
        res = decode_tracked_objects_cdr(bad, "map")
        assert res.items == [] and res.drops.get("bad_cdr") == 1, bad[:24]


# ------------------------------------------------------------------------------ reading the outputs back
def test_output_readers_give_stamp_and_object_positions_of_serialized_outputs():
    from msg_adapters.cdr_reader import header_stamp_ns
    from msg_adapters.output_readers import predicted_object_positions

    objects = _objects_for(["7", "8", "9"])   # with a polygon footprint and two classifications
    ids = list(objects)[:2] + ["obs", "no_tracked_object"]
    pred = _predictions(ids, seed=4)
    pred.positions[1, 3, 1] = float("nan")      # an actor without a path
    data = serialize_predicted_objects(pred, objects, {ids[0]: (0.5, -0.5, 0.25)})
    msg = deserialize_message(data, PredictedObjects)
    expected = [(uuid_hex(o.object_id), o.kinematics.initial_pose_with_covariance.pose.position.x,
                 o.kinematics.initial_pose_with_covariance.pose.position.y) for o in msg.objects]
    assert len(expected) == 6
    assert header_stamp_ns(data) == 42_500_000_000
    assert predicted_object_positions(data, 100) == expected
    assert predicted_object_positions(data, 2) == expected[:2]
    assert predicted_object_positions(serialize_message(PredictedObjects()), 5) == []
    with pytest.raises(ValueError):
        predicted_object_positions(data[:200], 100)


def test_cdr_objects_stamp_of_tracked_objects_bytes():
    from msg_adapters.objects import cdr_objects_stamp_ns

    msg = _tracked_msg(stamp=1234.5)
    want = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    assert cdr_objects_stamp_ns(serialize_message(msg), autoware=True) == want
