"""msg_adapters.cdr: byte-level serializers == the object encoders of msg_adapters.outputs.

Contract: ``deserialize_message(serialize_X(pred), T) == roundtrip(encode_X(pred))`` (roundtrip =
through rclpy's CDR, which rounds the float32 colour fields), and the bytes equal rclpy's
``serialize_message`` except in padding (rclpy leaves padding uninitialised; ours is zero).
"""
import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header
from trajectory_msgs.msg import MultiDOFJointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from node_helpers import small_predictions
from msg_adapters import cdr, cdr_writer
from msg_adapters.outputs import encode_interactions, encode_light_states, encode_markers, encode_trajectories
from tgn_ros.interactions.interaction_decision import InteractionDecision
from tgn_ros.predictions import Predictions
from tgn_ros.types import Interaction, LightState


def roundtrip(msg):
    return deserialize_message(serialize_message(msg), type(msg))


def assert_same(ours: bytes, ref_msg, msg_type):
    """Deserialized equal to the reference and byte-identical outside padding (where ours is 0)."""
    ref = serialize_message(ref_msg)
    assert ours[:4] == cdr_writer.ENCAPSULATION == ref[:4]
    assert len(ours) == len(ref)
    a, b = np.frombuffer(ours, np.uint8), np.frombuffer(ref, np.uint8)
    diff = np.nonzero(a != b)[0]
    assert not np.any(a[diff]), f"non-padding bytes differ at {diff[a[diff] != 0][:10]}"
    back = deserialize_message(ours, msg_type)
    assert back == roundtrip(ref_msg)
    return back


# ------------------------------------------------------------------------------ predictions

def _small():
    return small_predictions()


def _one_actor():
    T = 12
    pos = np.stack([np.linspace(0.0, 11.0, T), np.full(T, -3.5)], axis=1)[None]
    vel = np.zeros((1, T, 2))
    vel[0, 5:, 0] = 1.5
    return Predictions(7.0, "odom", 0.5, ["veh_12"], pos, vel, [], [], np.zeros((0, 3)), [],
                       np.zeros((0, 3)), [])


def _scene(n_actors=20, n_lights=5, seed=3, frame_id="map", T=12, stamp=1_700_000_123.456789):
    """Random but realistic scene: ids of every length mod 4, standing and moving actors, actor
    and element edges with all three labels, lights seen and hidden."""
    rng = np.random.default_rng(seed)
    ids = [f"{('veh', 'ped', 'bike', 'truck')[i % 4]}_{i}" for i in range(n_actors)]
    pos = rng.normal(0.0, 40.0, (n_actors, T, 2))
    vel = rng.normal(0.0, 4.0, (n_actors, T, 2))
    vel[: n_actors // 4] *= 0.05  # standing (below min_heading_speed most of the time)
    lights = [int(x) for x in rng.choice(200, n_lights, replace=False)]
    src, dst = [], []
    for i in ids:
        for j in ids:
            if i != j and rng.random() < 0.3:
                src.append(i)
                dst.append(j)
    for lid in lights:
        for i in ids[:3]:
            src.append(f"element:{lid}")
            dst.append(i)
    src.append("element:9999")  # no map position: its arrow is left out
    dst.append(ids[0] if ids else "nobody")
    logits = rng.normal(0.0, 1.5, (len(src), 3))
    probs = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
    probs[-1] = [0.0, 1.0, 0.0]
    light_probs = rng.dirichlet([1.0, 1.0, 1.0], n_lights)
    light_input = [LightState(i % 4) for i in range(n_lights)]
    return Predictions(stamp, frame_id, 0.5, ids, pos, vel, src, dst, probs, lights, light_probs,
                       light_input)


def _positions(pred):
    elements = {lid: (float(lid), -2.0 * lid) for lid in pred.light_ids}
    actors = {aid: (1.0 + k, 2.0 - k) for k, aid in enumerate(pred.actor_ids[::2])}
    return elements, actors


CASES = {
    "empty": lambda: Predictions.empty(5.0),
    "empty_stamp0": lambda: Predictions.empty(0.0, frame_id=""),
    "one_actor": _one_actor,
    "small": _small,
    "scene": _scene,
    "scene_frame_a": lambda: _scene(7, 2, seed=5, frame_id="a", stamp=-0.25),
    "scene_frame_abcde": lambda: _scene(11, 3, seed=6, frame_id="abcde"),
    "scene_pair_rule": lambda: _with_rule(_scene(14, 2, seed=8)),
}


def _with_rule(p):
    """A calibrated pair rule whose threshold lets negative pair margins through: published labels
    carry their confidence (texts of 6 and 7 characters), arrows its alpha."""
    p.interaction_decision = InteractionDecision(-1.5)
    return p


def test_pair_rule_scene_publishes_confidences_of_several_lengths():
    scored = CASES["scene_pair_rule"]().edge_scores
    conf = scored.confidence[scored.labels != Interaction.IGNORING]
    assert len(conf) >= 4 and len({len(f"{c:.4f}") % 4 for c in conf}) >= 2


@pytest.fixture(params=sorted(CASES))
def pred(request):
    return CASES[request.param]()


def test_scenes_cover_labels_and_lights():
    p = _scene()
    labels = set(p.edge_labels.tolist())
    assert labels == {Interaction.IGNORING, Interaction.GOING, Interaction.YIELDING}
    assert True in p.light_inferred and False in p.light_inferred
    assert len({len(a) % 4 for a in p.actor_ids}) == 4


# ------------------------------------------------------------------------------ writer

def test_writer_hand_computed_header_and_alignment():
    w = cdr_writer.CdrWriter()
    w.time(1.000000002)
    w.string("abcd")  # offsets 8..17 (counted from the byte after the encapsulation header)
    w.octet(7)  # offset 17
    w.array(np.array([1.5]))  # offset 18 -> padded to 24
    assert w.getvalue() == bytes.fromhex("00010000" "01000000" "02000000" "05000000" "6162636400" "07"
                                         "000000000000" "000000000000f83f")
    back = deserialize_message(bytes.fromhex("00010000" "01000000" "02000000" "03000000" "61620000"),
                               Header)
    assert (back.stamp.sec, back.stamp.nanosec, back.frame_id) == (1, 2, "ab")


# ------------------------------------------------------------------------------ serializers

def test_trajectories(pred):
    back = assert_same(cdr.serialize_trajectories(pred), encode_trajectories(pred), MultiDOFJointTrajectory)
    assert len(back.points) == (pred.positions.shape[1] if pred.actor_ids else 0)


def test_trajectories_options(pred):
    A = len(pred.actor_ids)
    yaw0 = [float("nan") if a % 3 == 0 else 0.3 * a for a in range(A)]
    assert_same(cdr.serialize_trajectories(pred, min_heading_speed=2.0, initial_yaw=yaw0),
                encode_trajectories(pred, min_heading_speed=2.0, initial_yaw=yaw0), MultiDOFJointTrajectory)


def test_interactions(pred):
    back = assert_same(cdr.serialize_interactions(pred), encode_interactions(pred), DiagnosticArray)
    assert len(back.status) == len(pred.edge_src)


def test_light_states(pred):
    back = assert_same(cdr.serialize_light_states(pred), encode_light_states(pred), DiagnosticArray)
    assert len(back.status) == len(pred.light_ids)


def test_markers(pred):
    elements, actors = _positions(pred)
    back = assert_same(cdr.serialize_markers(pred, element_positions=elements, actor_positions=actors),
                       encode_markers(pred, element_positions=elements, actor_positions=actors), MarkerArray)
    assert back.markers[0].action == Marker.DELETEALL
    assert_same(cdr.serialize_markers(pred, ns_prefix="x/yz"), encode_markers(pred, ns_prefix="x/yz"),
                MarkerArray)


def test_markers_draw_every_mode_with_its_confidence_as_opacity():
    """Actors with several paths (a K-mode model's modes; after every_object, the path sets): the
    most likely in ``tgn/paths`` as before, the others in ``tgn/other_paths``, thinner, alpha
    0.2 + 0.7 confidence; CDR bytes = message objects; a mode of probability 0 is not drawn."""
    p = _small()
    T = p.positions.shape[1]
    p.mode_positions = np.stack([p.positions, p.positions + 1.0, p.positions - 1.0], axis=1)
    p.mode_probs = np.array([[0.5, 0.3, 0.2], [1.0, 0.0, 0.0]])
    elements, actors = _positions(p)
    for q in (p, p.every_object()):
        back = assert_same(cdr.serialize_markers(q, element_positions=elements, actor_positions=actors),
                           encode_markers(q, element_positions=elements, actor_positions=actors), MarkerArray)
        other = [m for m in back.markers if m.ns == "tgn/other_paths"]
        assert [m.text for m in other] == [p.actor_ids[0]] * 2 and [m.id for m in other] == [0, 1]
        assert [round(m.color.a, 6) for m in other] == [round(0.2 + 0.7 * 0.3, 6), round(0.2 + 0.7 * 0.2, 6)]
        assert other[0].scale.x == 0.15 and len(other[0].points) == T + (p.actor_ids[0] in actors)
        np.testing.assert_allclose([[pt.x, pt.y] for pt in other[0].points[-T:]], p.positions[0] + 1.0)
        paths = [m for m in back.markers if m.ns == "tgn/paths"]
        assert len(paths) == 2 and all(m.color.a == pytest.approx(0.9) for m in paths)


def test_marker_defaults_match_the_message_class():
    """Every Marker field written (texture, uv_coordinates, mesh_file, ...) has the class default."""
    back = deserialize_message(cdr.serialize_markers(_small(), element_positions={7: (0.0, 1.0)}), MarkerArray)
    assert set(Marker.get_fields_and_field_types()) == {
        "header", "ns", "id", "type", "action", "pose", "scale", "color", "lifetime", "frame_locked",
        "points", "colors", "texture_resource", "texture", "uv_coordinates", "text", "mesh_resource",
        "mesh_file", "mesh_use_embedded_materials"}
    default = Marker()
    for m in back.markers:
        for f in ("lifetime", "frame_locked", "colors", "texture_resource", "texture", "uv_coordinates",
                  "mesh_resource", "mesh_file", "mesh_use_embedded_materials"):
            assert getattr(m, f) == getattr(default, f), f
        assert m.pose.orientation == default.pose.orientation
    assert [m.ns for m in back.markers] == ["", "tgn/paths", "tgn/paths", "tgn/interactions",
                                              "tgn/interactions", "tgn/lights"]


def test_odd_probabilities_and_ids():
    """Probabilities Python formats with other lengths or near rounding ties, non-ASCII ids."""
    p = _small()
    p.edge_probs = np.array([[0.03125, 0.99995, -0.0], [float("nan"), 12.5, 0.00005], [0.5, 0.25, 0.25]])
    p.actor_ids = ["a", "bé"]
    p.edge_dst = ["bé", "a", "a"]
    assert_same(cdr.serialize_interactions(p), encode_interactions(p), DiagnosticArray)
    assert_same(cdr.serialize_markers(p, element_positions={7: (1.0, 2.0)}),
                encode_markers(p, element_positions={7: (1.0, 2.0)}), MarkerArray)
    p.interaction_decision = InteractionDecision(0.0)  # a -> bé published, with a "-0.0000" probability
    assert p.edge_labels.tolist() == [Interaction.GOING, Interaction.IGNORING, Interaction.IGNORING]
    back = assert_same(cdr.serialize_interactions(p), encode_interactions(p), DiagnosticArray)
    assert [kv.key for kv in back.status[0].values] == ["IGNORING", "GOING", "YIELDING", "confidence"]
    p.light_probs = np.array([[float("inf"), -1.0, 0.06125], [1.0, 0.0, 0.0]])
    assert_same(cdr.serialize_light_states(p), encode_light_states(p), DiagnosticArray)


def test_format_probs_matches_python():
    rng = np.random.default_rng(0)
    vals = np.concatenate([rng.random(5000), rng.integers(0, 10001, 2000) / 10000.0,
                           (rng.integers(0, 20000, 2000) + 0.5) / 20000.0,  # decimal ties, near-ties
                           [0.0, -0.0, 1.0, 0.99995, 0.00005, 0.03125, 9.99994, 9.99995, 10.0, 123.4, -0.1,
                            float("nan"), float("inf"), -float("inf"), 1e300, 5e-324]])
    assert cdr.format_probs(vals) == [f"{v:.4f}" for v in vals.tolist()]


def test_bad_input_raises():
    p = _small()
    p.actor_ids = ["a"]
    for f in (cdr.serialize_trajectories, cdr.serialize_markers):
        with pytest.raises(ValueError, match="actor ids"):
            f(p)
    p = _small()
    p.edge_dst = ["b"]
    for f in (cdr.serialize_interactions, cdr.serialize_markers):
        with pytest.raises(ValueError, match="edge_dst"):
            f(p)
    with pytest.raises(ValueError, match="initial_yaw"):
        cdr.serialize_trajectories(_small(), initial_yaw=[0.0])


# ------------------------------------------------------------------------------ publishing

def test_publisher_accepts_serialized_bytes():
    """``Publisher.publish(bytes)`` (publish_raw) reaches a subscription as the reference message."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    from node_helpers import domain_for_test

    pred = _scene(6, 2, seed=4)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_for_test(11), signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = Node("cdr_test", context=ctx)
        got = []
        node.create_subscription(DiagnosticArray, "/cdr_test/interactions", got.append, 10)
        pub = node.create_publisher(DiagnosticArray, "/cdr_test/interactions", 10)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        deadline = time.monotonic() + 5.0
        while not got and time.monotonic() < deadline:
            pub.publish(cdr.serialize_interactions(pred))
            ex.spin_once(timeout_sec=0.05)
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    assert got and got[0] == roundtrip(encode_interactions(pred))
    assert math.isclose(got[0].header.stamp.sec, int(pred.stamp))


# ------------------------------------------------------------------------------ objects input
@pytest.mark.parametrize("stamp", [1797715526.123456789, 0.25])
def test_marker_objects_serializer_equals_encode_marker_objects(stamp):
    from msg_adapters.input_cdr import serialize_marker_objects
    from msg_adapters.objects import encode_marker_objects
    from tgn_ros.types import ObjectObservation

    rng = np.random.default_rng(1)
    classes = ["car", "vehicle", "pedestrian", "bicycle", "truck"]
    obs = [ObjectObservation(str(k), classes[k % len(classes)], stamp, float(x), float(y), float(yaw),
                             float(length), 1.8)
           for k, (x, y, yaw, length) in enumerate(zip(rng.normal(0, 300, 23), rng.normal(0, 300, 23),
                                                        rng.uniform(-4, 4, 23), rng.uniform(1, 12, 23)))]
    for observations, ended in ((obs, ["5", "1000"]), (obs[:1], []), ([], ["3"]), ([], [])):
        ref = encode_marker_objects(observations, stamp, "map", ended=ended)
        back = assert_same(serialize_marker_objects(observations, stamp, "map", ended=ended), ref, MarkerArray)
        assert len(back.markers) == len(observations) + len(ended)
    with pytest.raises(ValueError, match="not an integer"):
        serialize_marker_objects([ObjectObservation("a7", "car", stamp, 0.0, 0.0, 0.0)], stamp, "map")
    with pytest.raises(ValueError, match="not an integer"):
        serialize_marker_objects([], stamp, "map", ended=["x"])
