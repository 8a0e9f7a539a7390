"""tgn_ros.metrics: hand-computed ADE/FDE, disc geometry, collisions, classification report."""
import math

import numpy as np
import pytest

from tgn_ros.metrics import (actor_discs, ade_fde, classification_report, collision_rate,
                             finite_or_none, min_ade_fde, multimodal_errors, path_deviation,
                             trajectory_headings)


def test_ade_fde_hand_computed_and_incomplete_actor_excluded():
    t = 4
    gt = np.zeros((3, t, 2))
    gt[:, :, 0] = np.arange(1, t + 1)  # x = 1..4
    pred = gt.copy()
    pred[0, :, 1] += 3.0  # constant 3 m lateral error -> ade 3, fde 3
    pred[1, :, 0] += np.array([0.0, 0.0, 0.0, 4.0])  # only the last step is off by 4 -> ade 1, fde 4
    pred[2] += 100.0  # would dominate, but its future is incomplete
    mask = np.ones((3, t), bool)
    mask[2, 3] = False
    ade, fde, n = ade_fde(pred, gt, mask)
    assert n == 2
    assert ade == pytest.approx((3.0 + 1.0) / 2)
    assert fde == pytest.approx((3.0 + 4.0) / 2)


def test_ade_fde_no_complete_actor_is_nan_and_shapes_checked():
    ade, fde, n = ade_fde(np.zeros((1, 3, 2)), np.zeros((1, 3, 2)), np.array([[True, False, True]]))
    assert n == 0 and math.isnan(ade) and math.isnan(fde)
    with pytest.raises(ValueError):
        ade_fde(np.zeros((1, 3, 2)), np.zeros((1, 4, 2)), np.ones((1, 3), bool))


def test_actor_discs_cover_the_box():
    off, r = actor_discs(4.5, 1.8)
    assert r == pytest.approx(0.9)
    np.testing.assert_allclose(off, [-1.35, 0.0, 1.35])
    off, r = actor_discs(1.0, 2.0)  # shorter than wide: one disc
    assert r == pytest.approx(1.0) and off.tolist() == [0.0]


def test_trajectory_headings_follow_motion_and_keep_last_when_stopped():
    p = np.array([[[0, 0], [0, 1], [0, 1], [-1, 1]]], float)  # north, stop, west
    h = trajectory_headings(p, yaw0=np.array([0.0]))
    np.testing.assert_allclose(h[0], [math.pi / 2, math.pi / 2, math.pi / 2, math.pi])
    still = np.zeros((1, 3, 2))
    np.testing.assert_allclose(trajectory_headings(still, yaw0=np.array([0.7]))[0], [0.7] * 3)


def test_collision_rate_head_on_side_by_side_and_scenes():
    t = 3
    # A drives east along y=0 from x=0; B drives west along y=0 towards it: they meet at step 2.
    a = np.stack([np.array([0.0, 1.0, 2.0]), np.zeros(t)], -1)
    b = np.stack([np.array([10.0, 7.0, 4.0]), np.zeros(t)], -1)
    # front disc of A at x = 2 + 1.35 = 3.35, front disc of B at 4 - 1.35 = 2.65 -> overlap
    # C drives east 2.0 m to the side of A: discs 0.9 + 0.9 = 1.8 < 2.0 apart -> no collision
    c = a + np.array([0.0, 2.0])
    # D in another scene sits exactly on A: different scene, never a collision
    d = a.copy()
    pos = np.stack([a, b, c, d])
    sizes = np.tile([4.5, 1.8], (4, 1))
    yaw0 = np.array([0.0, math.pi, 0.0, 0.0])
    cr = collision_rate(pos, sizes, [0, 0, 0, 1], yaw0=yaw0)
    assert cr == pytest.approx(2 / 4)  # A and B collide
    # only C and D counted -> 0
    assert collision_rate(pos, sizes, [0, 0, 0, 1], yaw0=yaw0, valid=[False, False, True, True]) == 0.0
    # C moved to 1.7 m from A: 1.7 < 1.8 -> collides with A
    pos2 = pos.copy()
    pos2[2] = a + np.array([0.0, 1.7])
    assert collision_rate(pos2, sizes, [0, 0, 0, 1], yaw0=yaw0) == pytest.approx(3 / 4)


def test_collision_rate_end_to_end_gap_uses_heading():
    # two cars in a queue heading east, 4.6 m between centres (> length 4.5): front discs of the
    # rear car at +1.35 and rear disc of the front car at 4.6 - 1.35 = 3.25 -> 1.9 m apart > 1.8
    t = 2
    rear = np.zeros((t, 2))
    front = np.tile([4.6, 0.0], (t, 1))
    sizes = np.tile([4.5, 1.8], (2, 1))
    assert collision_rate(np.stack([rear, front]), sizes, [0, 0], yaw0=np.zeros(2)) == 0.0
    # 4.4 m between centres: discs at +1.35 and 4.4 - 1.35 = 3.05 are 1.7 m apart < 1.8 -> collide
    front2 = np.tile([4.4, 0.0], (t, 1))
    assert collision_rate(np.stack([rear, front2]), sizes, [0, 0], yaw0=np.zeros(2)) == 1.0
    # heading north, the cars are side by side 4.4 m apart: no overlap
    north = np.full(2, math.pi / 2)
    assert collision_rate(np.stack([rear, front2]), sizes, [0, 0], yaw0=north) == 0.0


def test_classification_report_hand_computed():
    y_true = [0, 0, 1, 1, 2, -1]
    y_pred = [0, 1, 1, 1, 0, 2]  # the -1 entry is ignored
    rep = classification_report(y_true, y_pred, ["A", "B", "C"])
    assert rep["count"] == 5
    assert rep["accuracy"] == pytest.approx(3 / 5)
    assert rep["confusion"] == [[1, 1, 0], [0, 2, 0], [1, 0, 0]]
    a, b, c = (rep["per_class"][k] for k in "ABC")
    assert a["precision"] == pytest.approx(0.5) and a["recall"] == pytest.approx(0.5) and a["f1"] == pytest.approx(0.5)
    assert b["precision"] == pytest.approx(2 / 3) and b["recall"] == 1.0 and b["f1"] == pytest.approx(0.8)
    assert math.isnan(c["precision"]) and c["recall"] == 0.0 and c["f1"] == 0.0 and c["support"] == 1
    assert rep["macro_f1"] == pytest.approx((0.5 + 0.8 + 0.0) / 3)
    empty = classification_report([], [], ["A"])
    assert empty["count"] == 0 and math.isnan(empty["accuracy"])
    with pytest.raises(ValueError):
        classification_report([0, 3], [0, 0], ["A", "B"])


def test_finite_or_none_for_json():
    assert finite_or_none({"a": float("nan"), "b": [1.0, float("inf")], "c": np.int64(2)}) == \
        {"a": None, "b": [1.0, None], "c": 2}


def test_min_ade_fde_hand_computed_each_minimum_on_its_own():
    gt = np.array([[[1.0, 0.0], [2.0, 0.0]], [[0.0, 0.0], [0.0, 4.0]], [[0.0, 0.0], [0.0, 0.0]]])
    nan = np.full((2, 2), np.nan)
    paths = np.stack([
        # actor 0: path 0 errors (1, 1): ADE 1, FDE 1; path 1 errors (0, 2): ADE 1, FDE 2 -> both path 0 (tie: first)
        np.stack([[[1.0, 1.0], [2.0, 1.0]], [[1.0, 0.0], [2.0, 2.0]], nan]),
        # actor 1: path 0 errors (0, 3): ADE 1.5, FDE 3; path 1 errors (2, 0.5): ADE 1.25, FDE 0.5;
        # path 2 errors (0, 1): ADE 0.5, FDE 1 -> minADE path 2, minFDE path 1
        np.stack([[[0.0, 0.0], [0.0, 1.0]], [[2.0, 0.0], [0.0, 3.5]], [[0.0, 0.0], [0.0, 5.0]]]),
        # actor 2: no finite path (a NaN point makes a path no path)
        np.stack([[[0.0, 0.0], [np.nan, 0.0]], nan, nan]),
    ])
    made, mfde, ia, jf = min_ade_fde(paths, gt)
    assert made[:2] == pytest.approx([1.0, 0.5]) and mfde[:2] == pytest.approx([1.0, 0.5])
    assert ia.tolist() == [0, 2, -1] and jf.tolist() == [0, 1, -1]
    assert math.isnan(made[2]) and math.isnan(mfde[2])
    # one path per actor: the plain ADE / FDE
    one = paths[:2, :1]
    made1, mfde1, _, _ = min_ade_fde(one, gt[:2])
    assert made1 == pytest.approx([1.0, 1.5]) and mfde1 == pytest.approx([1.0, 3.0])
    with pytest.raises(ValueError):
        min_ade_fde(paths[:, :, :, :1], gt)
    with pytest.raises(ValueError):
        min_ade_fde(paths, gt[:2])


def _straight(a=1, t=12, speed=2.0, dt=0.5):
    """(a, t, 2) true futures: straight along x at ``speed`` m/s."""
    x = speed * dt * np.arange(1, t + 1)
    return np.stack([np.stack([x, np.zeros(t)], axis=1)] * a)


def test_multimodal_errors_hand_computed():
    gt = _straight(2)
    paths = np.repeat(gt[:, None], 3, axis=1).copy()
    paths[0, 0, :, 1] = 3.0             # actor 0: 3 m to the side (0.7), 1 m to the side (0.3), no path
    paths[0, 1, :, 1] = 1.0
    paths[0, 2] = np.nan
    paths[1, :, :, 1] = [[2.5], [2.5], [4.0]]  # actor 1: every path 2.5 m or more off: a miss
    conf = np.array([[0.7, 0.3, 0.5], [0.2, 0.2, 0.1]])  # actor 0's third (NaN) path is no path
    got = multimodal_errors(paths, conf, gt)
    assert got["min_ade"].tolist() == pytest.approx([1.0, 2.5])
    assert got["min_fde"].tolist() == pytest.approx([1.0, 2.5])
    assert got["miss"].tolist() == [0.0, 1.0]
    assert got["best_confidence"].tolist() == pytest.approx([0.3, 0.4])   # renormalised over real paths
    assert got["brier_min_fde"].tolist() == pytest.approx([1.0 + 0.7 ** 2, 2.5 + 0.6 ** 2])
    # a zero confidence is no path; one path of confidence 1 = single-path FDE, no Brier term
    one = multimodal_errors(paths[:, 1:2], np.ones((2, 1)), gt)
    assert one["brier_min_fde"].tolist() == pytest.approx(one["min_fde"].tolist())
    none = multimodal_errors(paths, np.zeros((2, 3)), gt)
    assert np.isnan(none["miss"]).all() and np.isnan(none["brier_min_fde"]).all()
    with pytest.raises(ValueError, match="confidences"):
        multimodal_errors(paths, conf[:, :2], gt)


def test_path_deviation_takes_the_best_path_per_horizon():
    gt = _straight(1)
    paths = np.repeat(gt[:, None], 2, axis=1).copy()
    paths[0, 0, :, 1] = 0.5                              # 0.5 m off everywhere
    paths[0, 1, :, 1] = 0.2 * np.arange(1, 13)           # drifting: 0.2 m per step
    got = path_deviation(paths, gt, 0.5)                 # horizons 1, 2, 3, 5 s = 2, 4, 6, 10 steps
    assert got.shape == (1, 4)
    drift = [0.2 * np.mean(np.arange(1, n + 1)) for n in (2, 4, 6, 10)]
    assert got[0].tolist() == pytest.approx([min(0.5, d) for d in drift])
    assert got[0, 0] == pytest.approx(0.3) and got[0, 3] == pytest.approx(0.5)
    # a horizon beyond the prediction, a path broken before the horizon, an unknown truth
    assert np.isnan(path_deviation(paths, gt, 0.5, horizons=(7.0,))).all()
    broken = paths.copy()
    broken[0, 0, 3] = np.nan
    assert path_deviation(broken, gt, 0.5)[0].tolist() == pytest.approx([0.3, 0.5, 0.7, 1.1])
    g2 = gt.copy()
    g2[0, 1] = np.nan
    assert np.isnan(path_deviation(paths, g2, 0.5)).all()
