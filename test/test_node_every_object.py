"""TgnNode: a path for every tracked object.  Four cars (one beyond ``max_actors: 3``), a walking
pedestrian, a cyclist, a parked car and an animal (a class the map-based predictor does not know)
on sim time: every PredictedObjects message holds at least one finite path, 0.5 s spaced, for
every one of its objects; the model predicts three cars, the map-based predictor the others, and
/diagnostics counts them per source and class."""
import math

import numpy as np
import pytest

from msg_adapters.autoware import track_uuid, uuid_hex
from msg_adapters.objects import encode_marker_objects
from node_helpers import SCENE, T0, Harness, diag_values, domain_for_test, make_map, make_model, scene_observations
from tgn_ros.types import ObjectObservation

END = T0 + 3.5
PED, BIKE, PARKED, ANIMAL = "11", "12", "13", "14"
PED_SPEED = 1.2


def others(t: float):
    """The objects besides the cars, away from the lanes of the built-in junction (lanes along x = ±1.8
    and y = ±1.8 m): a pedestrian walking +x, a cyclist riding +y, a parked car, an animal."""
    dt = t - T0
    return [ObjectObservation(PED, "pedestrian", t, -15.0 + PED_SPEED * dt, 10.0, 0.0, 0.6, 0.6),
            ObjectObservation(BIKE, "bicycle", t, 20.0, -20.0 + 4.0 * dt, math.pi / 2, 1.8, 0.6),
            ObjectObservation(PARKED, "car", t, -25.0, -15.0, 0.2, 4.5, 1.8),
            ObjectObservation(ANIMAL, "animal", t, 30.0 + dt, 30.0, 0.0, 1.0, 0.5)]


def objects(t: float):
    return encode_marker_objects(scene_observations(t) + others(t), t, "map")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("every_object")
    h = Harness({"model_path": make_model(d), "map_path": make_map(d), "rate_hz": 2.0, "max_actors": 3},
                domain_for_test(33))
    try:
        yield h, h.drive(T0, END, 0.1, objects_fn=objects)
    finally:
        h.close()


def test_every_predicted_object_has_finite_paths_half_a_second_apart(run):
    h, cycles = run
    everyone = {track_uuid(str(s[0])).hex() for s in SCENE} | {track_uuid(t).hex() for t in (PED, BIKE, PARKED, ANIMAL)}
    checked = 0
    for msg in h.received["objects"]:
        for o in msg.objects:
            paths = o.kinematics.predicted_paths
            assert len(paths) >= 1, uuid_hex(o.object_id)
            assert sum(p.confidence for p in paths) == pytest.approx(1.0, abs=1e-5)
            assert [p.confidence for p in paths] == sorted((p.confidence for p in paths), reverse=True)
            for p in paths:
                assert (p.time_step.sec, p.time_step.nanosec) == (0, 500_000_000) and len(p.path) == 13
                assert all(math.isfinite(v) for q in p.path for v in (q.position.x, q.position.y, q.orientation.z,
                                                                      q.orientation.w))
            checked += 1
    assert checked > 0
    for t in sorted(cycles)[1:]:  # every cycle after the first input: all eight objects
        assert {uuid_hex(o.object_id) for o in cycles[t]["objects"].objects} == everyone


def test_the_model_predicts_three_cars_and_the_map_based_predictor_the_others(run):
    h, cycles = run
    last = cycles[END]
    v = diag_values(last["diagnostics"])
    assert int(v["actors"]) == 3 and int(v["objects_with_paths"]) == 8
    assert {k: int(x) for k, x in v.items() if k.startswith("paths.")} == {
        "paths.model.car": 3, "paths.map_based.car": 2, "paths.map_based.pedestrian": 1,
        "paths.map_based.bicycle": 1, "paths.map_based.animal": 1}
    assert int(v["map_based.unknown_class"]) >= len(cycles) - 1  # the animal, every cycle it is tracked
    assert int(v["graph.max_actors"]) >= 1 and int(v["objects.parked"]) >= 1
    # the markers name the source: the pedestrian, cyclist, parked car and animal in the map-based namespace
    ns = {m.text: m.ns for m in last["markers"].markers if m.ns.endswith("paths") and m.ns != "tgn/other_paths"}
    assert {ns[t] for t in (PED, BIKE, PARKED, ANIMAL)} == {"tgn/map_based_paths"}
    assert sorted(ns[str(s[0])] for s in SCENE) == ["tgn/map_based_paths"] + ["tgn/paths"] * 3
    assert sorted(last["trajectories"].joint_names) == sorted([str(s[0]) for s in SCENE] + [PED, BIKE, PARKED, ANIMAL])
    # the pedestrian walks on straight at its speed (this map has no crosswalk), the parked car stands
    by_id = {uuid_hex(o.object_id): o.kinematics.predicted_paths for o in last["objects"].objects}
    (walk,) = by_id[track_uuid(PED).hex()]
    xy = np.array([[q.position.x, q.position.y] for q in walk.path])
    np.testing.assert_allclose(np.diff(xy, axis=0), np.tile([PED_SPEED * 0.5, 0.0], (12, 1)), atol=0.05)
    (stand,) = by_id[track_uuid(PARKED).hex()]
    xy = np.array([[q.position.x, q.position.y] for q in stand.path])
    np.testing.assert_allclose(xy, np.tile([-25.0, -15.0], (13, 1)), atol=1e-6)
