"""tgn_ros.geometry: the heading rule shared by the trajectory encoders and the metrics."""
import math

import numpy as np
import pytest

from tgn_ros.geometry import motion_headings


def headings_by_definition(vectors, min_norm, initial=None):
    """The rule step by step: (A, T, 2) -> (A, T)."""
    a, t = vectors.shape[:2]
    out = np.zeros((a, t))
    for i in range(a):
        norm = np.hypot(vectors[i, :, 0], vectors[i, :, 1])
        raw = np.arctan2(vectors[i, :, 1], vectors[i, :, 0])
        long_steps = np.nonzero(norm >= min_norm)[0]
        if initial is not None and math.isfinite(float(initial[i])):
            prev = float(initial[i])
        elif len(long_steps):
            prev = float(raw[long_steps[0]])
        else:
            prev = 0.0
        for k in range(t):
            if norm[k] >= min_norm:
                prev = float(raw[k])
            out[i, k] = prev
    return out


def test_motion_headings_equal_the_definition():
    rng = np.random.default_rng(1)
    vel = rng.normal(0.0, 1.0, (30, 12, 2))
    vel[:5] *= 0.1
    vel[5, 3] = np.nan
    vel[6, 0] = [np.inf, 1.0]
    yaw0 = rng.normal(0.0, 2.0, 30)
    yaw0[::4] = np.nan
    for initial in (None, yaw0):
        for min_norm in (0.0, 0.5, 1.2, 10.0):
            got = motion_headings(vel, min_norm, initial)
            ref = headings_by_definition(vel, min_norm, initial)
            assert got.shape == ref.shape and got.tobytes() == ref.tobytes()
    assert motion_headings(np.zeros((0, 12, 2)), 0.5).shape == (0, 12)


def test_motion_headings_by_hand():
    # still, north, still, west: the first still step takes the initial yaw, the later one keeps north
    vel = np.array([[[0.0, 0.0], [0.0, 2.0], [0.1, 0.0], [-3.0, 0.0]]])
    np.testing.assert_allclose(motion_headings(vel, 0.5, [0.3])[0], [0.3, math.pi / 2, math.pi / 2, math.pi])
    # without an initial yaw the first long vector's direction fills in; never moving gives 0
    np.testing.assert_allclose(motion_headings(vel, 0.5)[0], [math.pi / 2, math.pi / 2, math.pi / 2, math.pi])
    np.testing.assert_allclose(motion_headings(np.zeros((1, 3, 2)), 0.5)[0], [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="vectors"):
        motion_headings(np.zeros((2, 3)), 0.5)
    with pytest.raises(ValueError, match="initial_yaw"):
        motion_headings(vel, 0.5, [])
