"""Kinematic fallback of implausible or off-map predictions (tgn_ros.model.kinematic_fallback)."""
import numpy as np
import pytest

from tgn_ros.model.kinematic_fallback import FallbackSpec, apply_fallback, fallback_reasons

DT = 0.5
T = DT * np.arange(1, 13)


def _inputs(speeds):
    n = len(speeds)
    past = np.zeros((n, 5, 6), np.float32)
    past[:, :, 4:6] = 1.0
    past[:, -1, 3] = speeds                      # velocity along the heading (node frame y)
    rasters = np.zeros((n, 7, 8, 8), np.uint8)
    rasters[:, 6, 4, 4] = 255                     # a vehicle lane in every raster
    return past, rasters


def test_implausible_paths_fall_back_to_constant_velocity():
    past, rasters = _inputs([0.0, 10.0, 10.0])
    traj = np.zeros((3, 12, 4), np.float32)
    traj[0, :, 1] = 0.5 * 4.0 * T ** 2                # a standing car at 4 m/s^2: beyond 2 m/s^2
    traj[1, :, 1] = 10.0 * T + 0.5 * 1.0 * T ** 2     # 10 m/s gently accelerating: plausible
    traj[2, :, 1] = 10.0 * T + 0.5 * 3.0 * T ** 2     # 10 m/s at 3 m/s^2: beyond
    out, reason = apply_fallback(traj, past, rasters, np.ones(3, bool), DT, FallbackSpec(max_accel=2.0, standing_speed=0.0))
    assert reason.tolist() == [1, 0, 1]
    np.testing.assert_allclose(out[0], 0.0)
    np.testing.assert_allclose(out[1], traj[1])
    np.testing.assert_allclose(out[2, :, 1], 10.0 * T, rtol=1e-6)
    np.testing.assert_allclose(out[2, :, 3], 10.0)
    # off: nothing changes
    same, none = apply_fallback(traj, past, rasters, np.ones(3, bool), DT, FallbackSpec(max_accel=0.0, max_lateral_accel=0.0, standing_speed=0.0))
    assert not none.any() and same is traj


def test_off_map_and_elements():
    past, rasters = _inputs([5.0, 5.0])
    rasters[0] = 0                                   # no vehicle lane around actor 0
    traj = np.zeros((2, 12, 4), np.float32)
    traj[:, :, 1] = 5.0 * T
    spec = FallbackSpec(max_accel=2.0, off_map=True, standing_speed=0.0)
    assert fallback_reasons(traj, past, rasters, np.array([True, True]), DT, spec).tolist() == [2, 0]
    # elements are never changed
    assert fallback_reasons(traj, past, rasters, np.array([False, False]), DT, spec).tolist() == [0, 0]
    nan = traj.copy()
    nan[1, 3, 0] = np.nan
    assert fallback_reasons(nan, past, rasters, np.array([True, True]), DT, FallbackSpec(standing_speed=0.0)).tolist() == [0, 1]


def test_standing_actors_without_an_element_neighbour_keep_standing():
    """Actors 0-3 and an element (node 4): 0 stands alone, 1 stands with an edge from the
    element, 2 moves, 3 stands but was not seen a step before (speed unknown)."""
    past, rasters = _inputs([0.1, 0.1, 5.0, 0.0, 0.0])
    past[3, -2, 4:6] = 0.0
    is_actor = np.array([True, True, True, True, False])
    edges = np.array([[4, 0, 2], [1, 2, 0]])          # element -> 1; actor edges 0 <-> 2
    traj = np.zeros((5, 12, 4), np.float32)
    traj[:4, :, 1] = 0.5 * 1.0 * T ** 2               # everyone starts at 1 m/s^2 (plausible)
    spec = FallbackSpec(max_accel=2.0, standing_speed=0.3)
    out, reason = apply_fallback(traj, past, rasters, is_actor, DT, spec, edges)
    assert reason.tolist() == [3, 0, 0, 0, 0]
    np.testing.assert_allclose(out[0, :, 1], 0.1 * T, rtol=1e-6)  # constant velocity: standing on
    np.testing.assert_allclose(out[1:], traj[1:])
    # the element edge counts in either direction
    _, back = apply_fallback(traj, past, rasters, is_actor, DT, spec, np.array([[1], [4]]))
    assert back.tolist() == [3, 0, 0, 0, 0]
    # off at 0; on without the graph is an error, not a silent guess
    assert not fallback_reasons(traj, past, rasters, is_actor, DT, FallbackSpec(standing_speed=0.0), edges).any()
    with pytest.raises(ValueError, match="edge_index"):
        fallback_reasons(traj, past, rasters, is_actor, DT, spec)


def _arc(speed, radius, straight_steps=0):
    """(12, 4) node-frame path at ``speed`` along +y: ``straight_steps`` straight, then a turn of
    ``radius`` to the right (radius 0 = straight on)."""
    s = speed * T
    pos = np.zeros((12, 2))
    for k, d in enumerate(s):
        d0 = speed * DT * straight_steps
        if radius <= 0 or d <= d0:
            pos[k] = (0.0, d)
        else:
            a = (d - d0) / radius
            pos[k] = (radius * (1 - np.cos(a)), d0 + radius * np.sin(a))
    out = np.zeros((12, 4), np.float32)
    out[:, :2] = pos
    return out


def test_lateral_accel_of_a_turn_at_speed():
    from tgn_ros.model.kinematic_fallback import lateral_accel
    paths = np.stack([_arc(12.0, 0.0), _arc(12.0, 20.0, 2), _arc(5.0, 10.0, 2), _arc(1.0, 0.5)])[:, None]
    v0 = np.array([[0.0, 12.0], [0.0, 12.0], [0.0, 5.0], [0.0, 1.0]])
    acc = lateral_accel(paths, v0, DT)[:, 0]
    assert acc[0] < 1e-9
    assert 5.0 < acc[1] < 9.0                      # v^2 / r = 7.2 m/s^2, sampled every 0.5 s
    assert 1.5 < acc[2] < 3.0                      # 2.5 m/s^2: a turn at town speed
    assert acc[3] == 0.0                           # below TURN_CHECK_SPEED: no heading to check
    bad = paths.copy()
    bad[0, 0, 5, 0] = np.nan
    assert np.isinf(lateral_accel(bad, v0, DT)[0, 0])


def test_sharp_turns_at_speed_fall_back_and_town_turns_stay():
    past, rasters = _inputs([12.0, 12.0, 5.0])
    traj = np.stack([_arc(12.0, 0.0), _arc(12.0, 20.0, 2), _arc(5.0, 15.0, 2)])  # 7.2 and 1.7 m/s^2
    spec = FallbackSpec(max_accel=0.0, max_lateral_accel=4.0, standing_speed=0.0)
    out, reason = apply_fallback(traj, past, rasters, np.ones(3, bool), DT, spec)
    assert reason.tolist() == [0, 1, 0]
    np.testing.assert_allclose(out[1, :, 1], 12.0 * T, rtol=1e-6)
    np.testing.assert_allclose(out[[0, 2]], traj[[0, 2]])
    # off (0): the same turn stays; the default (2 m/s^2) catches it too
    assert not fallback_reasons(traj, past, rasters, np.ones(3, bool), DT,
                                FallbackSpec(max_accel=0.0, max_lateral_accel=0.0, standing_speed=0.0)).any()
    assert fallback_reasons(traj, past, rasters, np.ones(3, bool), DT,
                            FallbackSpec(max_accel=0.0, standing_speed=0.0)).tolist() == [0, 1, 0]
    # any mode of a K-mode future counts
    modes = np.stack([traj[[0, 0, 2]], traj[[0, 1, 2]]], axis=1)  # (3, 2, 12, 4)
    assert fallback_reasons(modes, past, rasters, np.ones(3, bool), DT, spec).tolist() == [0, 1, 0]
