"""Every output carries the paths of every object: the model's actors and the map-based objects
(``Predictions.map_based``) in PredictedObjects (several paths with confidences, most likely first),
trajectories (the most likely path), markers (a namespace per source), Foxglove and /diagnostics."""
import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from msg_adapters.autoware import track_uuid, uuid_hex
from msg_adapters.autoware_outputs import PredictedObjects, encode_predicted_objects, serialize_predicted_objects
from msg_adapters.node_types import MarkerArray, MultiDOFJointTrajectory
from msg_adapters.outputs import decode_trajectories
from test_foxglove_scene import Decoded, _schema_fields
from tgn_ros.predictions import MAP_BASED, ObjectPaths, Predictions
from tgn_ros.replay.foxglove_scene import scene_update
from tgn_ros.ros.cycle_report import CycleResult, cycle_values
from tgn_ros.ros.node_io import encode_outputs
from tgn_ros.types import ObjectObservation

T = 6


def roundtrip(msg):
    return deserialize_message(serialize_message(msg), type(msg))


def mixed() -> Predictions:
    """One model car ("car", +x at 2 m/s) and the ego ("ego"); map-based: a pedestrian ("ped")
    with two paths (0.7 north, 0.3 east) and a parked car ("parked") standing."""
    steps = 0.5 * np.arange(1, T + 1)
    pos = np.stack([np.stack([2.0 * steps, np.zeros(T)], 1), np.stack([np.zeros(T), 10.0 + 3.0 * steps], 1)])
    vel = np.tile([[[2.0, 0.0]], [[0.0, 3.0]]], (1, T, 1))
    pred = Predictions(stamp=42.5, frame_id="map", dt=0.5, actor_ids=["car", "ego"], positions=pos, velocities=vel,
                       edge_src=["car"], edge_dst=["ego"], edge_probs=np.array([[0.1, 0.8, 0.1]]), light_ids=[],
                       light_probs=np.zeros((0, 3)), light_input=[],
                       current_poses=np.array([[0.0, 0.0, 0.0], [0.0, 10.0, math.pi / 2]]),
                       actor_sizes=np.array([[4.5, 1.8], [4.5, 1.8]]), classes=["car", "car"])
    north = np.stack([np.full(T, 5.0), 5.0 + 0.6 * np.arange(1, T + 1)], 1)
    east = np.stack([5.0 + 0.6 * np.arange(1, T + 1), np.full(T, 5.0)], 1)
    pred.map_based = ObjectPaths(["ped", "parked"], ["pedestrian", "car"],
                                 np.array([[5.0, 5.0, math.pi / 2], [20.0, -4.0, 0.3]]), np.array([[0.5, 0.5], [4.5, 1.8]]),
                                 [np.stack([north, east]), np.full((1, T, 2), [20.0, -4.0])],
                                 [np.array([0.7, 0.3]), np.ones(1)], ["pedestrian", "standing"])
    return pred


def tracked():
    return {t: ObjectObservation(t, c, 42.0, x, y, yaw) for t, c, x, y, yaw in
            [("car", "car", 0.0, 0.0, 0.0), ("ped", "pedestrian", 5.0, 5.0, 1.5), ("parked", "car", 20.0, -4.0, 0.3),
             ("ego", "car", 0.0, 10.0, 1.5)]}


def paths_by_object(msg):
    return {uuid_hex(o.object_id): o.kinematics.predicted_paths for o in msg.objects}


@pytest.mark.parametrize("serialize", [False, True])
def test_every_output_holds_every_object(serialize):
    pred = mixed()
    out = list(encode_outputs(pred, tracked(), {}, serialize, ego_id="ego"))
    types = (MultiDOFJointTrajectory, PredictedObjects, None, None, MarkerArray)
    if serialize:
        out = [deserialize_message(m, t) if t else m for m, t in zip(out, types)]
    traj, objects, _, _, markers = out
    ids, pos, _ = decode_trajectories(traj)
    assert ids == ["car", "ego", "ped", "parked"]
    np.testing.assert_allclose(pos[2], pred.map_based.paths[0][0])  # the most likely path
    # PredictedObjects: every object but the ego, each with >= 1 finite path of T + 1 poses 0.5 s apart
    got = paths_by_object(objects)
    assert set(got) == {track_uuid(t).hex() for t in ("car", "ped", "parked")}
    for tid, paths in got.items():
        assert len(paths) >= 1 and sum(p.confidence for p in paths) == pytest.approx(1.0)
        for p in paths:
            assert (p.time_step.sec, p.time_step.nanosec) == (0, 500_000_000) and len(p.path) == T + 1
            assert all(math.isfinite(v) for q in p.path for v in (q.position.x, q.position.y, q.orientation.w))
    ped = got[track_uuid("ped").hex()]
    assert [round(p.confidence, 6) for p in ped] == [0.7, 0.3]  # most likely first
    xy = np.array([[q.position.x, q.position.y] for q in ped[1].path])
    np.testing.assert_allclose(xy, np.vstack([[5.0, 5.0], pred.map_based.paths[0][1]]))
    assert [round(p.confidence, 6) for p in got[track_uuid("car").hex()]] == [1.0]
    # markers: the model's paths and the map-based ones in their own namespaces, the paths after an
    # object's most likely one in tgn/other_paths (the pedestrian's second, opacity from its 0.3)
    ns = {m.text: m.ns for m in markers.markers if m.ns.endswith("paths") and m.ns != "tgn/other_paths"}
    assert ns == {"car": "tgn/paths", "ego": "tgn/paths", "ped": "tgn/map_based_paths",
                  "parked": "tgn/map_based_paths"}
    other = [m for m in markers.markers if m.ns == "tgn/other_paths"]
    assert [m.text for m in other] == ["ped"] and other[0].color.a == pytest.approx(0.2 + 0.7 * 0.3)


def test_serialized_predicted_objects_with_several_paths_equal_the_message_objects():
    every = mixed().every_object()
    current = {a: tuple(every.current_poses[k]) for k, a in enumerate(every.actor_ids)}
    objects = tracked()
    del objects["parked"]  # a predicted object without a tracked one: a placeholder
    ref = roundtrip(encode_predicted_objects(every, objects, current))
    assert deserialize_message(serialize_predicted_objects(every, objects, current), PredictedObjects) == ref
    assert [len(p) for p in paths_by_object(ref).values()] == [1, 1, 2, 1]


def test_foxglove_draws_every_path_with_its_source():
    from foxglove.messages import SceneUpdate

    data = scene_update(mixed(), {}, {}).encode()
    schema = _schema_fields(SceneUpdate.get_schema().data)
    ents = {e.one("id", ""): e for e in Decoded(schema, "SceneUpdate", data).get("entities")}
    assert {k for k in ents if k.startswith("actor/")} == {"actor/car", "actor/ego", "actor/ped", "actor/parked"}

    def meta(e):
        return {kv.one("key", b"").decode(): kv.one("value", b"").decode() for kv in e.get("metadata")}

    assert meta(ents["actor/ped"]) == {"source": MAP_BASED, "class": "pedestrian", "confidences": "0.700,0.300"}
    assert meta(ents["actor/car"])["source"] == "model"
    lines = ents["actor/ped"].get("lines")
    assert len(lines) == 2 and lines[0].one("thickness") > lines[1].one("thickness")
    assert lines[0].get("color")[0].one("r") == pytest.approx(1.0)  # orange: map-based
    assert ents["actor/car"].get("lines")[0].get("color")[0].one("b") == pytest.approx(1.0)  # blue: the model's


def test_diagnostics_count_the_paths_per_source_and_class():
    pred = mixed()
    values = cycle_values(CycleResult(stamp=42.5, stamp_ns=42_500_000_000, predictions=pred), {}, {}, {}, 0.5)
    assert values["actors"] == 2 and values["objects_with_paths"] == 4
    assert {k: v for k, v in values.items() if k.startswith("paths.")} == {
        "paths.model.car": 2, "paths.map_based.pedestrian": 1, "paths.map_based.car": 1}


def test_no_actors_warning_only_when_no_object_has_a_path():
    from tgn_ros.ros.cycle_report import input_warnings

    pred = mixed()
    only_map_based = Predictions.empty(42.5)
    only_map_based.map_based = pred.map_based  # pedestrians only: the model has no actor
    delta = {"objects.messages": 2, "objects.observations": 4}
    assert input_warnings(only_map_based, delta, {}, 0.5) == []
    (line,) = input_warnings(Predictions.empty(42.5), delta, {}, 0.5)
    assert line.startswith("no actors although 2 objects messages with 4 observations arrived")


def test_the_paths_are_encoded_before_the_labels_are_computed():
    """``every_object`` leaves the labels to the first output that reads them: the trajectories and
    the predicted objects are encoded without them, the interactions output computes them once, and
    the markers of every object read the same labels."""
    pred = mixed()
    outputs = encode_outputs(pred, tracked(), {}, True, ego_id="ego")
    next(outputs)  # trajectories
    next(outputs)  # predicted objects
    assert pred._labels is None  # no label computed yet
    next(outputs)  # interactions
    scored = pred._labels[-1]
    assert pred.every_object().edge_scores is scored  # every object's labels are the actors'
    assert scored.labels.tolist() == [1]  # argmax GOING (no calibrated rule)
    list(outputs)
    assert pred._labels[-1] is scored  # not computed again for the markers
