"""Predictor: every live tracked object gets paths; the model predicts its graph's actors exactly
as before, the map-based predictor every other live track (other classes, parked, beyond
max_actors, non-finite model output); ``Predictions.every_object`` merges them for the outputs."""
import math

import numpy as np
import pytest

from node_helpers import T0, make_map, make_model, scene_observations
from tgn_ros.model.export import load_model
from tgn_ros.predictions import MAP_BASED, MODEL, ObjectPaths, Predictions
from tgn_ros import predictor as predictor_module
from tgn_ros.predictor import Predictor
from tgn_ros.ros.node_params import PARAMS, class_list, model_parameters, startup_overrides
from tgn_ros.scene.map_format import load_map
from tgn_ros.types import ObjectObservation

STAMP = T0 + 2.0
PED_V = 1.2


def extras(t: float, base):
    """A walking pedestrian, a cyclist, a car flagged parked and an object of an unknown class,
    placed off the scene's cars (``base``: the first car's observation at T0)."""
    x0, y0 = base.x, base.y
    dt = t - T0
    return [ObjectObservation("ped", "pedestrian", t, x0 + 8.0 + PED_V * dt, y0 + 8.0, 0.0, 0.5, 0.5, vx=PED_V, vy=0.0),
            ObjectObservation("bike", "bicycle", t, x0 - 8.0 + 4.0 * dt, y0 - 8.0, 0.0, 1.8, 0.6),
            ObjectObservation("parked", "car", t, x0 + 20.0, y0 + 20.0, 0.3, 4.5, 1.8, parked=True),
            ObjectObservation("ufo", "ufo", t, x0 + 30.0, y0 - 30.0, 0.0, 1.0, 1.0, vx=2.0, vy=1.0)]


def feed(p: Predictor, with_extras: bool = True) -> None:
    base = scene_observations(T0)[0]
    for k in range(21):
        t = T0 + 0.1 * k
        p.add_objects(scene_observations(t) + (extras(t, base) if with_extras else []))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("map_based_merge")
    return make_model(d), make_map(d)


def predictor(files, **graph) -> Predictor:
    model, map_path = files
    return Predictor(load_model(model), load_map(map_path), torch_threads=1, node_bucket=1, edge_bucket=1,
                     graph_overrides=graph or None)


def test_every_live_track_gets_paths_and_the_model_actors_keep_the_model_output(files):
    p = predictor(files, max_actors=3)
    feed(p)
    batch, _ = p.build(STAMP)
    model_only = p.infer(batch, STAMP)  # the model's outputs alone
    cycle = p.predict(batch, STAMP)
    pred = cycle.predictions
    # the model's actors: the same ids and paths as the model's outputs, classes set
    assert pred.actor_ids == model_only.actor_ids and len(pred.actor_ids) == 3
    np.testing.assert_array_equal(pred.positions, model_only.positions)
    np.testing.assert_array_equal(pred.edge_labels, model_only.edge_labels)
    assert pred.classes == ["car"] * 3 and pred.sources == []
    mb = pred.map_based
    # every live track has paths exactly once: the 4th car (beyond max_actors), the others
    assert sorted(pred.actor_ids + mb.ids) == sorted(p.track_ids) and not set(pred.actor_ids) & set(mb.ids)
    assert sorted(mb.ids) == sorted(["bike", "parked", "ped", "ufo"] + [t for t in "1234" if t not in pred.actor_ids])
    rules = dict(zip(mb.ids, mb.rules))
    assert rules["ped"] == "pedestrian" and rules["parked"] == "standing" and rules["ufo"] == "unknown_class"
    assert cycle.counts["map_based.unknown_class"] == 1
    for i, paths, conf in zip(mb.ids, mb.paths, mb.confidences):
        assert paths.shape[1:] == (12, 2) and len(paths) == len(conf) >= 1, i
        assert np.isfinite(paths).all() and conf.sum() == pytest.approx(1.0)
        assert np.all(np.diff(conf) <= 1e-12), i  # most likely first
    k = mb.ids.index("ped")
    cur = mb.current_poses[k]
    # the pedestrian walks straight on at its speed (no crosswalk on this map): 0.5 s steps of 0.6 m
    want = cur[:2] + np.outer(0.5 * np.arange(1, 13), [PED_V, 0.0])
    np.testing.assert_allclose(mb.paths[k][0], want, atol=1e-6)
    k = mb.ids.index("parked")
    np.testing.assert_allclose(mb.paths[k][0], np.repeat(mb.current_poses[k:k + 1, :2], 12, axis=0))
    k = mb.ids.index("ufo")  # unknown class: straight at constant velocity
    np.testing.assert_allclose(mb.paths[k][0], mb.current_poses[k, :2] + np.outer(0.5 * np.arange(1, 13), [2.0, 1.0]),
                               atol=1e-6)
    assert pred.path_counts() == {"model.car": 3, "map_based.car": 2, "map_based.pedestrian": 1,
                                  "map_based.bicycle": 1, "map_based.ufo": 1}
    assert "map_based" in pred.timings and "object_states" in pred.timings


def test_without_other_objects_the_predictions_are_those_of_the_model(files):
    p = predictor(files)
    feed(p, with_extras=False)
    batch, _ = p.build(STAMP)
    pred = p.predict(batch, STAMP).predictions
    assert len(pred.map_based) == 0 and sorted(pred.actor_ids) == sorted(p.track_ids)
    assert pred.every_object() is pred


def test_an_actor_with_a_non_finite_model_output_gets_map_based_paths(files, monkeypatch):
    p = predictor(files)
    feed(p, with_extras=False)
    batch, _ = p.build(STAMP)
    real = predictor_module.to_predictions

    def broken(*args, **kwargs):  # the first actor's converted output not finite
        out = real(*args, **kwargs)
        out[0].positions[0, 3, 0] = float("nan")
        return out

    monkeypatch.setattr(predictor_module, "to_predictions", broken)
    cycle = p.predict(batch, STAMP)
    gone = batch.node_ids[0]
    assert cycle.non_finite["output.non_finite_actor"] == 1
    assert gone not in cycle.predictions.actor_ids and cycle.predictions.map_based.ids == [gone]
    assert np.isfinite(cycle.predictions.map_based.paths[0]).all()


def test_model_classes_decide_who_the_model_predicts(files):
    p = predictor(files, vehicle_classes=("truck",))
    feed(p)
    pred = p.step(STAMP).predictions
    assert pred.actor_ids == [] and sorted(pred.map_based.ids) == sorted(p.track_ids)
    # the node parameter: empty or the model's own classes keep the model's configuration
    model_values = model_parameters(p.config)
    prm = {s.name: s.default for s in PARAMS}
    prm.update({k: v for k, v in model_values.items() if k != "model_classes"})
    assert prm["model_classes"] == "" and startup_overrides(prm, model_values)["graph_overrides"] == {}
    prm["model_classes"] = " Car, truck,car,, "
    assert class_list(prm["model_classes"]) == ("car", "truck")
    assert startup_overrides(prm, model_values)["graph_overrides"] == {"vehicle_classes": ("car", "truck")}
    prm["model_classes"] = ",".join(reversed(p.config.graph.vehicle_classes))  # the same set
    assert startup_overrides(prm, model_values)["graph_overrides"] == {}


def two_sources() -> Predictions:
    pos = np.cumsum(np.full((1, 4, 2), 0.5), axis=1)
    pred = Predictions(stamp=10.0, frame_id="map", dt=0.5, actor_ids=["car"], positions=pos, velocities=np.ones((1, 4, 2)),
                       edge_src=["car", "element:3"], edge_dst=["element:3", "car"],
                       edge_probs=np.array([[0.1, 0.8, 0.1], [0.2, 0.1, 0.7]]), light_ids=[], light_probs=np.zeros((0, 3)),
                       light_input=[], current_poses=np.array([[0.0, 0.0, 0.7]]), actor_sizes=np.array([[4.5, 1.8]]),
                       classes=["car"])
    walk = np.stack([np.outer(np.arange(1, 5), [0.0, 0.6]), np.outer(np.arange(1, 5), [0.6, 0.0])]) + [5.0, 5.0]
    pred.map_based = ObjectPaths(["ped"], ["pedestrian"], np.array([[5.0, 5.0, math.pi / 2]]), np.array([[0.5, 0.5]]),
                                 [walk], [np.array([0.75, 0.25])], ["pedestrian"])
    return pred


def test_every_object_appends_the_map_based_objects_with_their_source_and_paths():
    pred = two_sources()
    labels = pred.edge_labels.copy()
    every = pred.every_object()
    assert every.actor_ids == ["car", "ped"] and every.sources == [MODEL, MAP_BASED]
    assert every.classes == ["car", "pedestrian"] and len(every.map_based) == 0
    np.testing.assert_array_equal(every.positions[0], pred.positions[0])
    np.testing.assert_array_equal(every.positions[1], pred.map_based.paths[0][0])  # the most likely path
    np.testing.assert_allclose(every.velocities[1], np.tile([0.0, 1.2], (4, 1)))   # 0.6 m per 0.5 s
    np.testing.assert_array_equal(every.current_poses[1], [5.0, 5.0, math.pi / 2])
    np.testing.assert_array_equal(every.edge_labels, labels)
    paths, conf = every.paths_of(1)
    assert paths.shape == (2, 4, 2) and conf.tolist() == [0.75, 0.25]
    paths, conf = every.paths_of(0)
    assert paths.shape == (1, 4, 2) and conf.tolist() == [1.0]
    assert every.path_counts() == pred.path_counts() == {"model.car": 1, "map_based.pedestrian": 1}
