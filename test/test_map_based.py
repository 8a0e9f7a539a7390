"""The map-based predictor (Autoware map_based_prediction) on small maps made here."""
import math

import numpy as np
import pytest

from tgn_ros.model.map_based import MapBasedParams, MapBasedPredictor, quintic_to_zero
from tgn_ros.scene.builtin_scene import offset_polyline
from tgn_ros.scene.map_format import Crosswalk, Lane, MapData, Neighbour

T = 0.5 * np.arange(1, 13)  # the output times


def _lane(lid, pts, succ=(), vehicles=True, bicycles=None, width=3.5):
    c = np.asarray(pts, float)
    return Lane(lid, c, offset_polyline(c, width / 2), offset_polyline(c, -width / 2), vehicles, True, True,
                successors=list(succ), allows_bicycles=bicycles)


def _map(lanes, crosswalks=()):
    return MapData("test", "map", lanes=list(lanes), crosswalks=list(crosswalks), lane_graph="source")


def _arc(cx, cy, r, a0, a1, n=60):
    a = np.linspace(a0, a1, n)
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)


def _one(pred, p, v, cls="car", past=None):
    yaw = math.atan2(v[1], v[0])
    res = pred.predict(np.array([p], float), np.array([v], float), np.array([yaw]), [cls],
                       None if past is None else np.array([past], float))
    assert all(np.all(np.isfinite(x)) for x in res.paths)
    assert res.paths[0].shape[1:] == (12, 2) and res.confidences[0].sum() == pytest.approx(1.0)
    return res


def test_straight_lane_is_constant_velocity():
    pred = MapBasedPredictor(_map([_lane("a", [[0, 0], [300, 0]])]))
    res = _one(pred, [20.0, 0.0], [10.0, 0.0])
    assert res.rule == ["lanes"] and res.paths[0].shape == (1, 12, 2)
    cv = np.array([20.0, 0.0]) + T[:, None] * np.array([10.0, 0.0])
    assert np.max(np.hypot(*(res.paths[0][0] - cv).T)) < 0.1


def test_a_curve_is_followed_at_constant_speed():
    r = 50.0
    n = 400
    pred = MapBasedPredictor(_map([_lane("arc", _arc(0, 0, r, -math.pi / 2, math.pi, n))]))
    a = -math.pi / 2 + 0.5 * (1.5 * math.pi / (n - 1))  # the middle of the first segment: heading = the chord's
    res = _one(pred, [r * math.cos(a), r * math.sin(a)], [-10.0 * math.sin(a), 10.0 * math.cos(a)])
    path = res.paths[0][0]
    np.testing.assert_allclose(np.hypot(*path.T), r, atol=0.1)        # on the curve
    angle = np.unwrap(np.arctan2(path[:, 1], path[:, 0]))
    np.testing.assert_allclose(r * (angle - a), 10.0 * T, atol=0.15)  # 10 m/s along it
    cv_end = np.array([60.0, -r])
    assert np.hypot(*(path[-1] - cv_end)) > 20.0  # far from where straight motion would end


def test_a_fork_gives_one_path_per_branch():
    left = _arc(50, 40, 40, -math.pi / 2, 0.0, 30)
    lanes = [_lane("a", [[0, 0], [50, 0]], succ=["b", "c"]), _lane("b", [[50, 0], [150, 0]]), _lane("c", left)]
    pred = MapBasedPredictor(_map(lanes))
    res = _one(pred, [20.0, 0.0], [10.0, 0.0])
    paths, conf = res.paths[0], res.confidences[0]
    assert paths.shape == (2, 12, 2) and res.maneuvers[0] == ["lane_follow", "lane_follow"]
    np.testing.assert_allclose(conf, [0.5, 0.5])
    ends = sorted(paths[:, -1].tolist(), key=lambda e: e[1])
    np.testing.assert_allclose(ends[0], [80.0, 0.0], atol=0.1)           # straight on along b
    assert ends[1][1] > 5.0 and np.hypot(ends[1][0] - 50, ends[1][1] - 40) == pytest.approx(40.0, abs=0.2)  # on c


def test_a_standing_car_stays_and_an_offlane_car_goes_straight():
    pred = MapBasedPredictor(_map([_lane("a", [[0, 0], [300, 0]])]))
    res = _one(pred, [20.0, 0.0], [1.0, 0.0])   # below 1.39 m/s
    assert res.rule == ["standing"]
    np.testing.assert_allclose(res.paths[0][0], np.tile([20.0, 0.0], (12, 1)))
    res = _one(pred, [20.0, 30.0], [5.0, 1.0])  # 30 m from the lane
    assert res.rule == ["no_lane"]
    np.testing.assert_allclose(res.paths[0][0], [20.0, 30.0] + T[:, None] * np.array([5.0, 1.0]))
    res = _one(pred, [20.0, 0.0], [0.0, 8.0])   # across the lane: yaw 90 deg off
    assert res.rule == ["no_lane"]


def test_lane_change_detected_from_the_last_second():
    lanes = [_lane("r", [[0, 0], [300, 0]]), _lane("l", [[0, 3.5], [300, 3.5]])]
    lanes[0].left = Neighbour("l", True)
    lanes[1].right = Neighbour("r", True)
    pred = MapBasedPredictor(_map(lanes))
    v = [10.0, 0.6]
    # 1 s ago 0.2 m left of r's centre, now 0.8 m: 0.95 m from the left bound (< 0.5 x 3.5) and 0.6 m closer
    past = [[40.0, 0.2], [45.0, 0.5]]
    with_history = _one(pred, [50.0, 0.8], v, past=past)
    without = _one(pred, [50.0, 0.8], v)
    def best_end_y(res):
        return res.paths[0][int(np.argmax(res.confidences[0])), -1, 1]
    assert best_end_y(with_history) == pytest.approx(3.5, abs=0.05)  # the change to l is the most likely
    assert best_end_y(without) == pytest.approx(0.0, abs=0.05)       # lane follow on r
    assert "left_lane_change" in with_history.maneuvers[0]
    # no change allowed: the left path is gone
    lanes[0].left = Neighbour("l", False)
    lanes[1].right = Neighbour("r", False)
    res = _one(MapBasedPredictor(_map(lanes)), [50.0, 0.3], [10.0, 0.0])
    assert res.maneuvers[0] == ["lane_follow"]


def test_lateral_offset_closes_with_a_quintic_over_5_s():
    c3, c4, c5 = quintic_to_zero(1.0, 0.0, 5.0)
    d = lambda t: 1.0 + c3 * t ** 3 + c4 * t ** 4 + c5 * t ** 5
    assert d(5.0) == pytest.approx(0.0, abs=1e-9) and d(2.5) == pytest.approx(0.5)
    pred = MapBasedPredictor(_map([_lane("a", [[0, 0], [300, 0]])]))
    path = _one(pred, [20.0, 1.0], [10.0, 0.0]).paths[0][0]
    np.testing.assert_allclose(path[:, 1], [d(t) if t < 5 else 0.0 for t in T], atol=1e-6)
    np.testing.assert_allclose(path[:, 0], 20.0 + 10.0 * T, atol=1e-6)


def _crossing_map():
    road = [_lane("e", [[0, -1.75], [100, -1.75]]), _lane("w", [[100, 1.75], [0, 1.75]])]
    centre = np.array([[50.0, -5.0], [50.0, 5.0]])
    poly = np.array([[48.5, -5.0], [51.5, -5.0], [51.5, 5.0], [48.5, 5.0]])
    return _map(road, [Crosswalk("c", centre, poly)])


def test_pedestrian_heading_for_a_crosswalk_gets_a_path_over_it():
    pred = MapBasedPredictor(_crossing_map())
    res = _one(pred, [50.0, -8.0], [0.0, 1.2], cls="pedestrian")  # 3 m before the kerb, walking to it
    assert res.rule == ["pedestrian"] and res.maneuvers[0] == ["straight", "crosswalk"]
    np.testing.assert_allclose(res.confidences[0], [0.5, 0.5])
    cross = res.paths[0][1]
    np.testing.assert_allclose(cross[:, 0], 50.0, atol=1e-9)
    np.testing.assert_allclose(cross[:, 1], np.minimum(-8.0 + 1.39 * T, 5.0), atol=1e-6)  # at least 1.39 m/s
    away = _one(pred, [50.0, -8.0], [0.0, -1.2], cls="pedestrian")   # walking away: straight only
    assert away.maneuvers[0] == ["straight"]
    np.testing.assert_allclose(away.paths[0][0], [50.0, -8.0] + T[:, None] * np.array([0.0, -1.2]))
    inside = _one(pred, [50.0, 0.0], [0.0, 1.0], cls="Pedestrian")  # on the crosswalk: to the end ahead
    assert inside.maneuvers[0] == ["straight", "crosswalk"]
    np.testing.assert_allclose(inside.paths[0][1][-1], [50.0, 5.0], atol=1e-6)


def test_bicycles_use_their_lanes_else_walk_and_unknown_classes_go_straight():
    lanes = [_lane("road", [[0, 0], [300, 0]], bicycles=False), _lane("bike", [[0, 10], [300, 10]], vehicles=False,
                                                                       bicycles=True)]
    pred = MapBasedPredictor(_map(lanes))
    on_bike_lane = _one(pred, [20.0, 10.0], [5.0, 0.0], cls="bicycle")
    on_road = _one(pred, [20.0, 0.0], [5.0, 0.0], cls="bicycle")
    assert on_bike_lane.rule == ["lanes"] and on_road.rule == ["pedestrian"]
    # below the vehicles' 1.39 m/s: standing on a bicycle lane, off the bicycle lanes walking on at its speed
    slow_on_lane = _one(pred, [20.0, 10.0], [1.0, 0.0], cls="bicycle")
    slow_off_lane = _one(pred, [20.0, 0.0], [1.0, 0.0], cls="bicycle")
    assert slow_on_lane.rule == ["standing"] and slow_off_lane.rule == ["pedestrian"]
    np.testing.assert_allclose(slow_off_lane.paths[0][0], [20.0, 0.0] + T[:, None] * np.array([1.0, 0.0]))
    res = pred.predict(np.array([[20.0, 0.0], [5.0, 5.0]]), np.array([[10.0, 0.0], [1.0, 2.0]]), np.zeros(2),
                       ["car", "Animal"])
    assert res.rule == ["lanes", "unknown_class"] and res.counts()["unknown_class"] == 1
    np.testing.assert_allclose(res.paths[1][0], [5.0, 5.0] + T[:, None] * np.array([1.0, 2.0]))
    np.testing.assert_allclose(res.most_likely(12)[1], res.paths[1][0])


def test_bad_input_is_an_error_or_no_path_never_nan():
    pred = MapBasedPredictor(_map([_lane("a", [[0, 0], [300, 0]])]))
    res = pred.predict(np.array([[np.nan, 0.0], [20.0, 0.0]]), np.array([[1.0, 0.0], [np.inf, 0.0]]),
                       np.array([0.0, np.nan]), ["car", "car"])
    assert res.rule == ["invalid", "standing"] and res.paths[0].shape == (0, 12, 2)
    assert np.all(np.isfinite(res.paths[1]))
    with pytest.raises(ValueError, match="classes"):
        pred.predict(np.zeros((2, 2)), np.zeros((2, 2)), np.zeros(2), ["car"])
    with pytest.raises(ValueError, match="past_positions"):
        pred.predict(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros(1), ["car"], np.zeros((1, 3)))
    with pytest.raises(ValueError, match="positive"):
        MapBasedPredictor(_map([]), MapBasedParams(dt=0.0))
