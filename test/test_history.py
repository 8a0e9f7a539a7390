"""HistoryBuffer resampling / drops / expiry / parked rule, LightStateBuffer, VehicleLaneIndex."""
import math

import numpy as np
import pytest

from tgn_ros.config import HistorySpec
from tgn_ros.tracking.history import HistoryBuffer
from tgn_ros.scene.lane_index import VehicleLaneIndex
from tgn_ros.tracking.light_buffer import LightStateBuffer
from tgn_ros.scene.map_format import Lane, MapData
from tgn_ros.types import LightObservation, LightState, ObjectObservation, TrackEnd

SPEC = HistorySpec()


def obs(tid, t, x, y, yaw=0.0, **kw):
    return ObjectObservation(tid, kw.pop("cls", "car"), float(t), float(x), float(y), float(yaw), **kw)


def jittered_stamps(t0, t1, seed, gap=None):
    """10 Hz stamps with +-20 ms jitter on [t0, t1]; optional (a, b) gap with no stamps."""
    rng = np.random.default_rng(seed)
    base = np.arange(t0, t1 + 1e-9, 0.1)
    s = base + rng.uniform(-0.02, 0.02, base.shape)
    if gap is not None:
        s = s[(s < gap[0]) | (s > gap[1])]
    return s


def cycle(hb, t):
    """One consumer cycle at ``t``, as ``ScenePipeline.build`` runs it: expire, read, count."""
    hb.expire(t)
    snap = hb.snapshot(t)
    hb.add_counts(snap.counts)
    return snap.actors


def grid(t, spec=SPEC):
    return t - spec.dt * np.arange(spec.history - 1, -1, -1)


def straight_lane(lid, p0, p1, vehicles=True):
    c = np.array([p0, p1], float)
    return Lane(lid, c, c + [0, 1.75], c - [0, 1.75], allows_vehicles=vehicles)


# ---------------------------------------------------------------------------- resampling
def test_constant_velocity_jittered_with_gap_matches_truth_and_estimates_velocity():
    v = np.array([8.0, -3.0])
    p0 = np.array([10.0, 20.0])
    # 0.3 s without input around the grid state at 7.5 s (inputs at ~7.2 and ~7.6)
    stamps = jittered_stamps(0.0, 9.5, seed=3, gap=(7.25, 7.55))
    hb = HistoryBuffer(SPEC)
    for s in stamps:
        p = p0 + v * s
        assert hb.add(obs("a", s, p[0], p[1], math.atan2(v[1], v[0])))
    h = cycle(hb, 9.5)
    assert h.track_ids == ["a"] and h.mask.all()
    truth = p0 + v * grid(9.5)[:, None]
    np.testing.assert_allclose(h.positions[0], truth, atol=1e-6)  # linear motion: exact
    np.testing.assert_allclose(h.velocities[0], np.tile(v, (5, 1)), atol=1e-6)
    assert h.yaw[0] == pytest.approx(math.atan2(-3, 8))
    assert h.positions.shape == (1, 5, 2) and h.velocities.shape == (1, 5, 2)


def test_constant_turn_jittered_with_gap_within_few_cm():
    r, speed, th0 = 40.0, 10.0, 2.9  # heading passes +pi during the history
    w = speed / r

    def truth(t):
        th = th0 + w * t
        centre = np.array([-r * math.sin(th0), r * math.cos(th0)])
        pos = centre + r * np.array([math.sin(th), -math.cos(th)])
        return pos, th, speed * np.array([math.cos(th), math.sin(th)])

    stamps = jittered_stamps(0.0, 4.5, seed=7, gap=(2.35, 2.65))
    hb = HistoryBuffer(SPEC)
    for s in stamps:
        p, th, _ = truth(s)
        hb.add(obs("turn", s, p[0], p[1], math.atan2(math.sin(th), math.cos(th))))
    t = 4.5
    h = cycle(hb, t)
    assert h.mask.all()
    for k, g in enumerate(grid(t)):
        p, th, vv = truth(g)
        # linear interpolation: chord error over <= 0.45 s between inputs (the gap),
        # r (1 - cos(w 0.45 / 2)) = 6.3 cm; elsewhere (<= 0.14 s) r (1 - cos(w 0.07)) = 0.6 cm
        bound = r * (1 - math.cos(w * (0.45 if abs(g - 2.5) < 0.01 else 0.14) / 2)) + 1e-3
        assert np.linalg.norm(h.positions[0, k] - p) < bound, (g, h.positions[0, k], p)
        # finite differences over +-0.25 s of the chord interpolant
        assert np.linalg.norm(h.velocities[0, k] - vv) < 0.1, (g, h.velocities[0, k], vv)
    _, th_now, _ = truth(t)
    d_yaw = math.atan2(math.sin(h.yaw[0] - th_now), math.cos(h.yaw[0] - th_now))
    assert abs(d_yaw) < 0.01 and -math.pi <= h.yaw[0] <= math.pi


def test_yaw_interpolated_across_pi():
    hb = HistoryBuffer(SPEC, max_extrapolation=0.0)
    hb.add(obs("a", 0.0, 0.0, 0.0, 3.1))
    hb.add(obs("a", 1.0, -1.0, 0.0, -3.1))  # +0.0832 rad CCW, through +-pi
    h = cycle(hb, 0.5)
    assert abs(math.sin(h.yaw[0] - math.pi)) < 1e-9 and math.cos(h.yaw[0]) < 0
    np.testing.assert_allclose(h.positions[0, -1], [-0.5, 0.0])


def test_given_velocity_is_interpolated_not_estimated_when_asked_for():
    hb = HistoryBuffer(HistorySpec(input_velocity=True))
    ignoring = HistoryBuffer(SPEC)  # the default: velocities from the positions, as in training
    for k in range(31):  # standing still but the tracker says 1.0 -> 2.0 m/s in x
        t = 0.1 * k
        hb.add(obs("a", t, 5.0, 5.0, vx=1.0 + t / 3.0, vy=0.0))
        ignoring.add(obs("a", t, 5.0, 5.0, vx=1.0 + t / 3.0, vy=0.0))
    h = cycle(hb, 3.0)
    np.testing.assert_allclose(h.velocities[0, :, 0], 1.0 + grid(3.0) / 3.0, atol=1e-9)
    np.testing.assert_allclose(h.positions[0], np.full((5, 2), 5.0))
    h = cycle(ignoring, 3.0)
    np.testing.assert_allclose(h.velocities[0], np.zeros((5, 2)), atol=1e-9)
    np.testing.assert_allclose(h.positions[0], np.full((5, 2), 5.0))


def test_gap_longer_than_max_gap_masks_state():
    hb = HistoryBuffer(SPEC)
    ts = list(np.round(np.arange(0.0, 2.0001, 0.1), 6)) + list(np.round(np.arange(3.5, 5.0001, 0.1), 6))
    for t in ts:
        hb.add(obs("a", t, 2.0 * t, 0.0))
    h = cycle(hb, 5.0)  # grid 3.0 3.5 4.0 4.5 5.0; 3.0 lies in a 1.5 s gap (> max_gap 1.0)
    np.testing.assert_array_equal(h.mask[0], [False, True, True, True, True])
    np.testing.assert_array_equal(h.positions[0, 0], [0.0, 0.0])
    np.testing.assert_array_equal(h.velocities[0, 0], [0.0, 0.0])
    np.testing.assert_allclose(h.positions[0, 1:, 0], [7.0, 8.0, 9.0, 10.0], atol=1e-9)
    # in the past, inside the gap: no current state -> not an actor
    assert len(cycle(hb, 2.5)) == 0 and hb.counters["no_current_state"] == 1
    # states before the first input are masked too
    h = HistoryBuffer(SPEC)
    for t in (1.0, 1.1, 1.2):
        h.add(obs("b", t, 0.0, 0.0))
    assert cycle(h, 1.2).mask[0].tolist() == [False, False, False, False, True]


def test_current_state_extrapolated_at_most_max_gap():
    spec = HistorySpec(max_track_age=2.0)
    hb = HistoryBuffer(spec)
    for k in range(21):
        hb.add(obs("a", 0.1 * k, 3.0 * 0.1 * k, 1.0))  # 3 m/s in x, no input velocity
    h = cycle(hb, 2.4)  # 0.4 s after the newest input
    assert h.mask[0, -1]
    np.testing.assert_allclose(h.positions[0, -1], [3.0 * 2.4, 1.0], atol=1e-9)
    np.testing.assert_allclose(h.velocities[0, -1], [3.0, 0.0], atol=1e-9)
    h = cycle(hb, 3.2)  # 1.2 s after: beyond max_gap, not expired -> not an actor
    assert len(h) == 0 and len(hb) == 1
    assert hb.counters["no_current_state"] == 1


def test_single_observation_velocity_unknown_counted():
    hb = HistoryBuffer(SPEC)
    hb.add(obs("a", 1.0, 4.0, 2.0))
    h = cycle(hb, 1.0)
    assert h.mask[0].tolist() == [False] * 4 + [True]
    np.testing.assert_array_equal(h.velocities[0, -1], [0.0, 0.0])
    assert hb.counters["velocity_unknown"] == 1


def test_memory_bounded_at_high_rate_and_history_still_spanned():
    hb = HistoryBuffer(SPEC)
    for k in range(6001):  # 100 Hz for 60 s
        t = 0.01 * k
        hb.add(obs("a", t, 5.0 * t, 0.0))
    assert hb.num_stored("a") <= hb.capacity <= 100 and hb.num_stored("zz") == 0
    h = cycle(hb, 60.0)
    assert h.mask.all()
    np.testing.assert_allclose(h.positions[0, :, 0], 5.0 * grid(60.0), atol=1e-6)
    np.testing.assert_allclose(h.velocities[0, :, 0], 5.0, atol=1e-6)


# ---------------------------------------------------------------------------- drops
def test_bad_inputs_dropped_counted_and_not_stored():
    hb = HistoryBuffer(SPEC, max_tracks=2)
    for k in range(11):
        assert hb.add(obs("a", 0.1 * k, 0.1 * k, 0.0))
    ref = cycle(hb, 1.0)
    bad = [
        (obs("a", 0.55, 99.0, 0.0), "out_of_order"),
        (obs("a", 1.0, 99.0, 0.0), "duplicate"),
        (obs("a", 1.05, float("nan"), 0.0), "non_finite"),
        (obs("a", 1.05, 0.0, float("inf")), "non_finite"),
        (obs("a", 1.05, 0.0, 0.0, float("nan")), "non_finite"),
        (obs("a", 1.05, 0.0, 0.0, vx=float("inf"), vy=0.0), "non_finite"),
        (obs("a", 1.05, 0.0, 0.0, length=float("nan")), "non_finite"),
        (obs("a", float("nan"), 0.0, 0.0), "non_finite"),
        (obs("a", 1.05, 0.0, 0.0, width=0.0), "bad_size"),
        (obs("a", 1.05, 99.0, 0.0, frame_id="odom"), "wrong_frame"),
        (obs("a", 50.0, 99.0, 0.0), "future_stamp"),
    ]
    for o, _ in bad:
        assert hb.add(o) is False
    expected = {}
    for _, reason in bad:
        expected[reason] = expected.get(reason, 0) + 1
    assert hb.counters == expected
    after = cycle(hb, 1.0)
    np.testing.assert_array_equal(after.positions, ref.positions)
    np.testing.assert_array_equal(after.velocities, ref.velocities)
    # track bound
    assert hb.add(obs("b", 1.0, 0.0, 5.0))
    assert hb.add(obs("c", 1.0, 0.0, 9.0)) is False
    assert hb.counters["too_many_tracks"] == 1 and len(hb) == 2
    c = hb.counters
    c["x"] = 1  # a copy
    assert "x" not in hb.counters
    hb.reset_counters()
    assert hb.counters == {}


def test_expiry_and_track_end():
    hb = HistoryBuffer(SPEC)  # max_track_age 1.0
    for k in range(11):
        hb.add(obs("old", 0.1 * k, 0.0, 0.0))
        hb.add(obs("new", 1.0 + 0.1 * k, 5.0, 0.0))
        hb.add(obs("other", 1.0 + 0.1 * k, 9.0, 0.0))
    h = cycle(hb, 2.1)  # "old" last seen 1.0 -> 1.1 s ago
    assert hb.counters["expired"] == 1 and set(hb.track_ids) == {"new", "other"}
    assert h.track_ids == ["new", "other"]
    hb.end_track(TrackEnd("new", 2.1))
    assert hb.track_ids == ["other"]
    hb.end_track(TrackEnd("nope", 2.1))
    assert hb.counters["delete_unknown"] == 1
    hb.add(obs("x", 2.0, 1.0, 1.0))
    hb.end_track(TrackEnd(None, 2.1))
    assert len(hb) == 0 and len(cycle(hb, 2.1)) == 0
    assert hb.counters["deleted"] == 3
    # a deleted id starts afresh (no out-of-order against the old track)
    assert hb.add(obs("new", 0.5, 1.0, 1.0))


def test_track_end_of_one_class():
    hb = HistoryBuffer(SPEC)
    hb.add(obs("car", 1.0, 0.0, 0.0))
    hb.add(obs("truck", 1.0, 5.0, 0.0, cls="truck"))
    hb.end_track(TrackEnd(None, 1.1, object_class="car"))
    assert hb.track_ids == ["truck"] and hb.counters["deleted"] == 1
    hb.end_track(TrackEnd(None, 1.1, object_class="bus"))  # no such tracks: nothing happens
    assert hb.track_ids == ["truck"] and hb.counters["deleted"] == 1


def test_snapshot_is_pure_and_expiry_explicit():
    hb = HistoryBuffer(SPEC)  # max_track_age 1.0
    for k in range(11):
        hb.add(obs("old", 0.1 * k, 0.0, 0.0))
        hb.add(obs("new", 1.0 + 0.1 * k, 5.0, 0.0))
    hb.add(obs("single", 2.0, 9.0, 0.0))
    first = hb.snapshot(2.1)
    again = hb.snapshot(2.1)
    # "old" (last seen 1.0) has no current state at 2.1 and stays stored until expire
    assert first.actors.track_ids == again.actors.track_ids == ["new", "single"]
    np.testing.assert_array_equal(first.actors.positions, again.actors.positions)
    assert first.counts == again.counts == {"no_current_state": 1, "parked": 0, "velocity_unknown": 1}
    assert set(hb.track_ids) == {"old", "new", "single"} and hb.counters == {}
    hb.expire(2.1)
    assert set(hb.track_ids) == {"new", "single"} and hb.counters == {"expired": 1}
    assert hb.snapshot(2.1).counts["no_current_state"] == 0


def test_time_jump_back_expires_future_tracks():
    hb = HistoryBuffer(SPEC, max_future=10.0)
    hb.add(obs("a", 100.0, 0.0, 0.0))
    assert len(cycle(hb, 5.0)) == 0 and len(hb) == 0
    assert hb.counters["expired_future"] == 1


# ---------------------------------------------------------------------------- parked rule
def _parked_scene(lane_index):
    hb = HistoryBuffer(SPEC, lane_index=lane_index)
    for k in range(31):  # 3 s at 10 Hz
        t = 0.1 * k
        hb.add(obs("off_lane_still", t, 0.0, 10.0 + 0.02 * (-1) ** k))   # 10 m from the lane, noise
        hb.add(obs("queued", t, 20.0, 0.3))                              # on the lane, waiting
        hb.add(obs("off_lane_moving", t, 2.0 * t, -10.0))                 # parking lot, 2 m/s
        hb.add(obs("flagged", t, 3.0 * t, 0.0, parked=True))             # input flag wins
        if t >= 2.0:
            hb.add(obs("off_lane_new", t, 40.0, 10.0))                    # only 1 s stationary
    return hb


def test_parked_rule_with_lane_index():
    idx = VehicleLaneIndex(MapData("m", "map", [straight_lane("l", (-100, 0), (100, 0)),
                                                  straight_lane("walk", (-100, 10), (100, 10), False)]))
    hb = _parked_scene(idx)
    h = cycle(hb, 3.0)
    assert h.track_ids == ["off_lane_moving", "off_lane_new", "queued"]
    assert hb.counters["parked"] == 2


def test_parked_rule_without_lane_index_only_flag():
    hb = _parked_scene(None)
    h = cycle(hb, 3.0)
    assert h.track_ids == ["off_lane_moving", "off_lane_new", "off_lane_still", "queued"]
    assert hb.counters["parked"] == 1


# ---------------------------------------------------------------------------- lights
def test_light_state_buffer_staleness_unknown_and_drops():
    lb = LightStateBuffer([7, 9, 11], max_age=1.0)
    assert lb.add(LightObservation(7, LightState.RED, 10.0))
    assert lb.add(LightObservation(9, LightState.GREEN, 9.0))
    assert lb.add(LightObservation(42, LightState.GREEN, 10.0)) is False
    assert lb.add(LightObservation(7, LightState.GREEN, 9.5)) is False     # out of order
    assert lb.add(LightObservation(7, LightState.GREEN, 10.0)) is False    # duplicate
    assert lb.add(LightObservation(7, LightState.GREEN, float("nan"))) is False
    drops = {"unknown_light_id": 1, "out_of_order": 1, "duplicate": 1, "non_finite": 1}
    read = lb.states(10.5)
    assert read.states == {7: LightState.RED, 9: LightState.UNKNOWN, 11: LightState.UNKNOWN}
    assert read.counts == {"stale": 1, "never_seen": 1}
    assert lb.counters == drops  # the read counts nothing itself
    lb.add_counts(read.counts)
    assert lb.counters == {**drops, "stale": 1, "never_seen": 1}
    assert lb.add(LightObservation(7, LightState.YELLOW, 10.6))
    assert lb.states(11.0).states[7] == LightState.YELLOW
    assert lb.states(11.7).states[7] == LightState.UNKNOWN


# ---------------------------------------------------------------------------- lane index
def test_vehicle_lane_index_distances_hand_computed():
    c = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    m = MapData("m", "map", [Lane("l", c, c, c), straight_lane("walk", (0, 3), (10, 3), False)])
    idx = VehicleLaneIndex(m, spacing=1.0, cell=10.0)
    q = np.array([[5.0, 3.0], [12.0, 5.0], [13.0, 12.0], [-2.0, 0.0], [5.2, -0.7],
                  [100.0, 100.0], [5.0, 12.0], [float("nan"), 0.0]])
    d = idx.distance(q)
    np.testing.assert_allclose(d[:6], [3.0, 2.0, math.sqrt(13.0), 2.0, 0.7, np.inf])
    assert d[6] == pytest.approx(math.sqrt(29.0))  # corner (10, 10)
    assert math.isnan(d[7])
    assert idx.max_distance == 9.5
    assert idx.distance(np.zeros((0, 2))).shape == (0,)
    empty = VehicleLaneIndex(MapData("e", "map", [straight_lane("walk", (0, 0), (1, 0), False)]))
    assert np.isinf(empty.distance(np.zeros((3, 2)))).all()
    with pytest.raises(ValueError):
        idx.distance(np.zeros((3,)))


def test_vehicle_lane_index_matches_brute_force():
    rng = np.random.default_rng(0)
    lanes = []
    for k in range(6):
        pts = np.cumsum(rng.uniform(-8, 8, (6, 2)), axis=0) + rng.uniform(0, 60, 2)
        lanes.append(Lane(f"l{k}", pts, pts, pts))
    idx = VehicleLaneIndex(MapData("m", "map", lanes), spacing=1.0, cell=6.0)
    q = rng.uniform(-20, 90, (400, 2))
    got = idx.distance(q)
    best = np.full(len(q), np.inf)
    for lane in lanes:
        a, b = lane.centerline[:-1], lane.centerline[1:]
        d = b - a
        t = np.clip(np.einsum("qsk,sk->qs", q[:, None] - a[None], d) / np.einsum("sk,sk->s", d, d), 0, 1)
        dist = np.linalg.norm(q[:, None] - a[None] - t[..., None] * d[None], axis=-1).min(axis=1)
        best = np.minimum(best, dist)
    near = best <= idx.max_distance
    np.testing.assert_allclose(got[near], best[near], atol=1e-9)
    assert np.isinf(got[~near]).all()


def test_input_outage_longer_than_max_future_does_not_block_later_input():
    """After a >10 s gap the next observations are accepted again (they were once all dropped
    as future_stamp until a restart)."""
    buf = HistoryBuffer(HistorySpec(), max_future=10.0)
    ob = lambda t, x: ObjectObservation("1", "vehicle", t, x, 0.0, 0.0)
    assert buf.add(ob(100.0, 0.0)) and buf.add(ob(100.5, 5.0))
    # no snapshot in between (e.g. a paused consumer): the buffer still holds the old track
    assert buf.add(ob(115.5, 150.0)) is False
    assert buf.counters.get("future_stamp") == 1
    # the consumer's clock moves on: its expiry removes the old track and re-anchors the check
    assert len(cycle(buf, 115.6)) == 0 and len(cycle(buf, 129.9)) == 0
    for k in range(6):
        assert buf.add(ob(130.0 + 0.5 * k, 10.0 * k)), k
    snap = cycle(buf, 132.5)
    assert snap.track_ids == ["1"] and snap.mask[0].all()
    # a garbage far-future stamp is still refused
    assert buf.add(ob(1e6, 0.0)) is False


# ---------------------------------------------------------------------------- future stamps
def test_light_future_stamp_is_dropped_and_never_holds_the_light():
    lb = LightStateBuffer([3], max_age=1.0, max_future=0.5)
    # with the caller's clock: 1e6 s ahead is dropped, 0.4 s ahead is within the limit
    assert lb.add(LightObservation(3, LightState.RED, 10.0 + 1e6), now=10.0) is False
    assert lb.counters == {"future_stamp": 1}
    assert lb.add(LightObservation(3, LightState.RED, 10.6), now=10.0) is False
    assert lb.add(LightObservation(3, LightState.GREEN, 10.0), now=10.0)
    assert lb.states(10.1).states[3] == LightState.GREEN
    assert lb.add(LightObservation(3, LightState.GREEN, 10.5), now=10.1)  # 0.4 s ahead
    assert lb.add(LightObservation(3, LightState.RED, 10.5 + 1e6), now=10.2, max_future=2e6)  # the call's limit
    assert lb.counters == {"future_stamp": 2}
    # without a clock nothing is checked at add, but the consumer's expiry frees the light
    lb = LightStateBuffer([3], max_age=1.0, max_future=0.5)
    assert lb.add(LightObservation(3, LightState.RED, 1e6))
    assert lb.add(LightObservation(3, LightState.GREEN, 10.0)) is False  # out_of_order behind the future stamp
    lb.expire(10.0)
    assert lb.counters == {"out_of_order": 1, "expired_future": 1}
    assert lb.states(10.0).states[3] == LightState.UNKNOWN
    assert lb.add(LightObservation(3, LightState.GREEN, 10.1))
    lb.expire(10.2)
    assert lb.states(10.2).states[3] == LightState.GREEN and lb.counters["expired_future"] == 1
    with pytest.raises(ValueError):
        lb.expire(float("nan"))


def test_future_stamp_against_the_callers_clock_even_into_an_empty_store():
    hb = HistoryBuffer(SPEC, max_future=0.5)
    assert hb.add(obs("f", 1010.0, 0.0, 0.0), now=10.0) is False
    assert hb.add(obs("a", 10.4, 0.0, 0.0), now=10.0)
    assert hb.add(obs("a", 10.6, 0.0, 0.0), now=10.0) is False
    assert hb.add(obs("b", 30.0, 0.0, 0.0), now=10.0, max_future=30.0)  # the call's limit
    assert hb.counters == {"future_stamp": 2} and hb.track_ids == ["a", "b"]


def test_reference_time_follows_the_live_tracks_after_a_future_stamp():
    hb = HistoryBuffer(SPEC, max_future=10.0)
    # into an empty store before any cycle there is no reference: the future stamp gets in
    assert hb.add(obs("f", 1000.0, 0.0, 0.0))
    for k in range(5):
        assert hb.add(obs("a", 10.0 + 0.1 * k, 0.1 * k, 0.0))
    assert hb.reference_time == 1000.0
    cycle(hb, 10.4)  # the consumer's clock removes it ...
    assert hb.track_ids == ["a"] and hb.counters["expired_future"] == 1
    assert hb.reference_time == pytest.approx(10.4)  # ... and with it its stamp
    # so the future check is on again: another far-future stamp is refused
    assert hb.add(obs("g", 500.0, 0.0, 0.0)) is False
    assert hb.counters["future_stamp"] == 1
    # a track end, too, hands the reference back to the remaining tracks
    assert hb.add(obs("h", 20.0, 0.0, 0.0))
    assert hb.reference_time == 20.0
    hb.end_track(TrackEnd("h", 10.5))
    assert hb.reference_time == pytest.approx(10.4)


def test_eviction_never_drops_a_track_inside_its_age_limit():
    # max_track_age 1.0; without a clock: a future stamp that got in before the first cycle
    hb = HistoryBuffer(SPEC, max_tracks=3, max_future=10.0)
    assert hb.add(obs("f", 1000.0, 0.0, 0.0))
    assert hb.add(obs("a", 10.0, 0.0, 0.0)) and hb.add(obs("b", 10.0, 5.0, 0.0))
    hb.expire(10.0)  # the consumer's clock: f expired_future
    assert hb.add(obs("c", 10.1, 9.0, 0.0))
    assert hb.add(obs("d", 10.2, 12.0, 0.0)) is False  # full: nothing is stale, so nothing is evicted
    assert hb.track_ids == ["a", "b", "c"]
    assert hb.counters == {"expired_future": 1, "too_many_tracks": 1}
    # with the caller's clock: a track stamped ahead (within max_future) does not move the limit
    hb = HistoryBuffer(SPEC, max_tracks=3, max_future=10.0)
    assert hb.add(obs("old", 8.5, 0.0, 0.0), now=8.5)
    assert hb.add(obs("a", 10.0, 5.0, 0.0), now=10.0)
    assert hb.add(obs("ahead", 19.0, 9.0, 0.0), now=10.0)
    assert hb.add(obs("c", 10.1, 12.0, 0.0), now=10.1)  # evicts only "old" (1.6 s old at 10.1)
    assert hb.track_ids == ["a", "ahead", "c"] and hb.counters == {"expired": 1}
    assert hb.add(obs("d", 10.2, 15.0, 0.0), now=10.2) is False
    assert hb.track_ids == ["a", "ahead", "c"] and hb.counters["too_many_tracks"] == 1
