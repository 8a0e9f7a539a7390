"""Left-hand traffic: the model sees left-hand maps mirrored (y -> -y) and its outputs come back in
the real map frame (``tgn_ros.scene.driving_side``, ``ScenePipeline(mirror=...)``, ``Predictor``)."""
import dataclasses
import math

import numpy as np
import pytest

from node_helpers import INPUT_LIGHTS, SCENE, T0, scene_observations
from tgn_ros.jobs.whatif import map_frame_view
from tgn_ros.model.export import load_model
from tgn_ros.predictor import Predictor
from tgn_ros.ros.node_params import PARAMS, model_parameters
from tgn_ros.ros.startup import make_predictor
from tgn_ros.scene.builtin_scene import builtin_map
from tgn_ros.scene.driving_side import (DRIVING_SIDE_CHOICES, mirror_map, mirror_points, mirror_poses,
                                        resolve_driving_side)
from tgn_ros.scene.map_format import infer_driving_side
from tgn_ros.sumo.convert_map import convert_net
from tgn_ros.sumo.networks import CI_NETWORK, build_network, get_network, lefthand
from tgn_ros.types import LightObservation, LightState
from tgn_ros.whatif.counterfactual import counterfactual_outputs

STAMP = T0 + 2.0


def _mirror_obs(o):
    return dataclasses.replace(o, y=-o.y, yaw=-o.yaw, vy=None if o.vy is None else -o.vy)


def _predict(model, map_data, mirror_inputs: bool, side: str = "auto"):
    """The Predictor on ``map_data`` fed the node tests' scene (mirrored when ``mirror_inputs``) for 2 s
    at 10 Hz with the input lights; -> (predictor, Predictions at STAMP)."""
    p = Predictor(model, map_data, torch_threads=1, driving_side=side)
    for k in range(21):
        t = T0 + 0.1 * k
        obs = scene_observations(t)
        p.add_objects([_mirror_obs(o) for o in obs] if mirror_inputs else obs)
        p.add_lights([LightObservation(i, LightState.parse(s), t) for i, s in INPUT_LIGHTS.items()])
    return p, p.step(STAMP).predictions


@pytest.fixture(scope="module")
def model(shipped_model):
    return load_model(shipped_model)


@pytest.fixture(scope="module")
def right_and_left(model):
    """The built-in (right-hand) scene, and its left-hand copy: the mirrored map with the mirrored tracks."""
    right_map = builtin_map()
    left_map = mirror_map(right_map)
    return _predict(model, right_map, False), _predict(model, left_map, True)


def _assert_mirrored(a, b, atol=1e-3):
    """``b`` is the mirror image of ``a``: paths, velocities, current poses; the same ids, edges, labels, lights."""
    assert b.actor_ids == a.actor_ids and len(a.actor_ids) == len(SCENE)
    np.testing.assert_allclose(b.positions, mirror_points(a.positions), atol=atol)
    np.testing.assert_allclose(b.velocities, mirror_points(a.velocities), atol=atol)
    np.testing.assert_allclose(b.current_poses[:, :2], mirror_poses(a.current_poses)[:, :2], atol=1e-6)
    dyaw = np.angle(np.exp(1j * (b.current_poses[:, 2] + a.current_poses[:, 2])))
    np.testing.assert_allclose(dyaw, 0.0, atol=1e-6)
    assert (b.edge_src, b.edge_dst) == (a.edge_src, a.edge_dst) and len(a.edge_src) > 0
    np.testing.assert_allclose(b.edge_probs, a.edge_probs, atol=1e-4)
    np.testing.assert_array_equal(b.edge_labels, a.edge_labels)
    assert b.light_ids == a.light_ids and len(a.light_ids) > 0
    assert b.light_input == a.light_input and b.light_states == a.light_states
    assert b.light_inferred == a.light_inferred and any(a.light_inferred)
    np.testing.assert_allclose(b.light_probs, a.light_probs, atol=1e-4)


# ----------------------------------------------------------------------------- the mirror
def test_mirror_map_swaps_sides_and_is_its_own_inverse():
    m = builtin_map()
    mm = mirror_map(m)
    assert m.driving_side == "right" and mm.driving_side == "left"
    lane, ml = m.lanes[0], mm.lanes[0]
    assert ml.id == lane.id and ml.successors == lane.successors
    np.testing.assert_array_equal(ml.centerline, lane.centerline * [1.0, -1.0])
    np.testing.assert_array_equal(ml.left_boundary, lane.right_boundary * [1.0, -1.0])
    np.testing.assert_array_equal(ml.right_boundary, lane.left_boundary * [1.0, -1.0])
    for a, b in zip(m.lanes, mm.lanes):
        assert (b.left_is_marker, b.right_is_marker) == (a.right_is_marker, a.left_is_marker)
        assert (b.left, b.right) == (a.right, a.left)
        assert b.turn == {"left": "right", "right": "left"}.get(a.turn, a.turn)
    assert {r.turn for r in m.turn_regions} == {"left", "right"}
    assert [r.turn for r in mm.turn_regions] == [{"left": "right", "right": "left"}[r.turn] for r in m.turn_regions]
    for a, b in zip(m.elements, mm.elements):
        assert b.id == a.id and b.kind == a.kind
        assert math.isclose(math.sin(b.heading + a.heading), 0.0, abs_tol=1e-12)
    back = mirror_map(mm)
    assert back.driving_side == "right"
    for a, b in zip(m.lanes, back.lanes):
        np.testing.assert_array_equal(b.left_boundary, a.left_boundary)
        assert (b.turn, b.left, b.right, b.left_is_marker) == (a.turn, a.left, a.right, a.left_is_marker)
    assert m.lanes[0].centerline[0, 1] != 0.0 or m.lanes[0].centerline[-1, 1] != 0.0  # the test sees a mirror


def test_mirror_arrays():
    pts = np.array([[[1.0, 2.0], [3.0, -4.0]]])
    np.testing.assert_array_equal(mirror_points(pts), [[[1.0, -2.0], [3.0, 4.0]]])
    np.testing.assert_array_equal(mirror_poses(np.array([[1.0, 2.0, 0.5]])), [[1.0, -2.0, -0.5]])
    assert pts[0, 0, 1] == 2.0  # a copy


def test_resolve_driving_side():
    right, left = builtin_map(), mirror_map(builtin_map())
    assert DRIVING_SIDE_CHOICES == ("auto", "right", "left")
    assert resolve_driving_side("auto", right)[:2] == ("right", False)
    side, mirror, why = resolve_driving_side("auto", left)
    assert (side, mirror) == ("left", True) and "the map's" in why and "mirrored" in why
    side, mirror, why = resolve_driving_side("right", left)
    assert (side, mirror) == ("right", False) and "overriding the map's left" in why
    assert resolve_driving_side("left", right)[:2] == ("left", True)
    with pytest.raises(ValueError, match="driving_side"):
        resolve_driving_side("up", right)


# ----------------------------------------------------------------------------- the model
def test_left_hand_copy_gives_the_mirrored_predictions(right_and_left):
    """Model outputs on the left-hand copy of a right-hand scene are the mirror of the right-hand ones:
    the model saw the same scene; interactions (ids, labels) and light states are the same."""
    (pr, a), (pl, b) = right_and_left
    assert (pr.driving_side, pr.mirror, pl.driving_side, pl.mirror) == ("right", False, "left", True)
    _assert_mirrored(a, b)


def test_without_the_mirror_the_model_sees_another_scene(model, right_and_left):
    """The left-hand copy with driving_side right: the model sees left-hand traffic, and its paths are not
    the mirror of the right-hand ones (so the equality above is the mirror's doing)."""
    (_, a), _ = right_and_left
    p, c = _predict(model, mirror_map(builtin_map()), True, side="right")
    assert not p.mirror and "overriding the map's left" in p.driving_side_note
    assert np.abs(c.positions - mirror_points(a.positions)).max() > 0.5


def test_predictions_are_in_the_real_map_frame(right_and_left):
    """On the left-hand map the outputs are where the tracks are: current poses are the input poses at
    the stamp, and the paths leave them along the input heading."""
    _, (pl, b) = right_and_left
    last = {o.track_id: o for o in map(_mirror_obs, scene_observations(STAMP))}
    for k, tid in enumerate(b.actor_ids):
        o = last[tid]
        np.testing.assert_allclose(b.current_poses[k, :2], [o.x, o.y], atol=1e-6)
        assert math.isclose(math.cos(b.current_poses[k, 2] - o.yaw), 1.0, abs_tol=1e-9)
        speed = {str(s[0]): s[3] for s in SCENE}[tid]
        if speed > 0:
            step = b.positions[k, 0] - [o.x, o.y]
            assert step @ [math.cos(o.yaw), math.sin(o.yaw)] > 0.5 * speed * b.dt
    assert pl.pipeline.mirror and len(pl.pipeline.history.track_ids) == len(SCENE)


def test_whatif_on_a_left_hand_map_is_in_the_real_frame(model, right_and_left):
    """tgn whatif's counterfactuals on the left-hand copy (the Predictor's batch, of the mirrored scene):
    the base run is the Predictor's prediction (the mirror of the right-hand one), a flipped light
    changes it, and the pictures draw the nodes where the tracks are."""
    (pr, a), (pl, b) = right_and_left
    batch, _ = pl.build(STAMP)
    assert batch.meta["mirrored"]
    res = counterfactual_outputs(model, batch, lights=["1:red"])
    np.testing.assert_allclose(res.base.positions, b.positions, atol=1e-4)
    np.testing.assert_allclose(res.base.positions, mirror_points(a.positions), atol=1e-3)
    assert np.abs(res.perturbed.positions - res.base.positions).max() > 1e-3
    view = map_frame_view(batch)
    rows = [batch.node_ids.index(t) for t in b.actor_ids]
    np.testing.assert_allclose(view.node_poses[rows, :2], b.current_poses[:, :2], atol=1e-9)
    right_batch, _ = pr.build(STAMP)
    assert not right_batch.meta["mirrored"] and map_frame_view(right_batch) is right_batch


def test_driving_side_parameter_overrides_the_map(model, right_and_left):
    """driving_side left on the right-hand map: the model sees it mirrored, i.e. the left-hand copy as it
    is (driving_side right); the outputs are the mirror of each other."""
    right_map = builtin_map()
    p, a = _predict(model, right_map, False, side="left")
    assert p.mirror and "parameter driving_side, overriding the map's right" in p.driving_side_note
    _, b = _predict(model, mirror_map(right_map), True, side="right")
    _assert_mirrored(a, b)


def test_node_parameter_reaches_the_predictor(model):
    spec = {p.name: p for p in PARAMS}["driving_side"]
    assert spec.default == "auto" and spec.choices == DRIVING_SIDE_CHOICES
    prm = {p.name: p.default for p in PARAMS}
    values = model_parameters(model.pipeline_config)
    prm.update(values)
    left = mirror_map(builtin_map())
    auto = make_predictor(model, "torchscript", left, prm, values, "map")
    assert (auto.driving_side, auto.mirror) == ("left", True) and "the map's" in auto.driving_side_note
    forced = make_predictor(model, "torchscript", left, dict(prm, driving_side="right"), values, "map")
    assert (forced.driving_side, forced.mirror) == ("right", False)
    assert "parameter driving_side" in forced.driving_side_note


# ----------------------------------------------------------------------------- SUMO
def test_lefthand_twin_of_a_network(tmp_path):
    """``<name>_lh``: the same spec built with netconvert --lefthand; its map drives on the left (the net's
    flag and the lanes agree), on the same junctions and lane count as the right-hand net."""
    twin = get_network("val_grid3_lh")
    base = get_network("val_grid3")
    assert twin == lefthand(base) and twin.name == "val_grid3_lh" and twin.split == base.split
    assert twin.netconvert_options[-2:] == ("--lefthand", "true") and twin.seed == base.seed
    assert twin.digest() != base.digest()
    with pytest.raises(KeyError):
        get_network("nowhere_lh")
    right = convert_net(build_network(CI_NETWORK, str(tmp_path)), "r").map
    left = convert_net(build_network(lefthand(CI_NETWORK), str(tmp_path)), "l").map
    assert (right.driving_side, infer_driving_side(right.lanes)) == ("right", "right")
    assert (left.driving_side, infer_driving_side(left.lanes)) == ("left", "left")
    assert len(left.lanes) == len(right.lanes) and len(left.elements) == len(right.elements)
