"""Autolabeler: crossings, following, parallel lanes, merges, stationary actors, missing futures."""
import math

import numpy as np
import pytest

from tgn_ros.interactions.autolabel import conflict_times, label_interactions
from tgn_ros.types import Interaction

IGN, GO, YLD = int(Interaction.IGNORING), int(Interaction.GOING), int(Interaction.YIELDING)
T = 13  # current state + 12 future steps
DT = 0.5
TIMES = np.arange(T) * DT


def line(p0, v):
    """(T, 2) constant-velocity positions from p0."""
    return np.asarray(p0, float) + np.outer(TIMES, v)


def along(points, speed):
    """(T, 2) positions moving at ``speed`` along the polyline ``points`` from its start."""
    pts = np.asarray(points, float)
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    s = np.minimum(TIMES * speed, cum[-1])
    return np.stack([np.interp(s, cum, pts[:, 0]), np.interp(s, cum, pts[:, 1])], axis=1)


def run(paths, mask=None, edges=None, **kw):
    p = np.stack(paths)
    a = p.shape[0]
    m = np.ones((a, T), bool) if mask is None else mask
    sizes = np.tile([4.5, 1.8], (a, 1))
    if edges is None:
        ii, jj = np.nonzero(~np.eye(a, dtype=bool))
        edges = np.stack([ii, jj])
    return (label_interactions(p, m, sizes, edges, DT, **kw),
            conflict_times(p, m, sizes, edges, DT), edges)


def lab(labels, edges, i, j):
    k = np.flatnonzero((edges[0] == i) & (edges[1] == j))
    assert k.size == 1
    return int(labels[k[0]])


def test_perpendicular_crossing_first_goes_antisymmetric_hand_computed_times():
    i = line((-20, 0), (10, 0))   # at the crossing (0, 0) at t = 2
    j = line((0, -40), (0, 10))   # at the crossing at t = 4
    labels, times, edges = run([i, j])
    assert labels.dtype == np.int64 and labels.shape == (2,)
    assert lab(labels, edges, 0, 1) == GO and lab(labels, edges, 1, 0) == YLD
    # corridor entries: tol = 1.8 m before the crossing point
    np.testing.assert_allclose(times[(edges[0] == 0)][0], [1.82, 3.82], atol=1e-9)
    np.testing.assert_allclose(times[(edges[0] == 1)][0], [3.82, 1.82], atol=1e-9)
    # order of actors / edges does not matter
    labels2, _, edges2 = run([j, i])
    assert lab(labels2, edges2, 1, 0) == GO and lab(labels2, edges2, 0, 1) == YLD
    only_one = np.array([[1], [0]])
    assert run([i, j], edges=only_one)[0].tolist() == [YLD]


def test_crossing_at_t0_is_visible_with_current_state():
    i = line((0, 0), (10, 0))      # already on the crossing
    j = line((0, -20), (0, 10))    # reaches it at t = 2
    labels, times, edges = run([i, j])
    assert lab(labels, edges, 0, 1) == GO and lab(labels, edges, 1, 0) == YLD
    np.testing.assert_allclose(times[edges[0] == 0][0], [0.0, 1.82], atol=1e-9)


def test_following_same_lane_is_ignoring_both_ways():
    leader = line((15, 0), (8, 0))
    follower = line((0, 0), (10, 0))  # faster, catches up but stays behind
    labels, times, edges = run([follower, leader])
    assert labels.tolist() == [IGN, IGN]
    # the leader starts inside the follower's corridor (t = 0): without the following rule
    # it would "go" -- check the rule is what makes it IGNORING
    assert times[edges[0] == 1][0][0] == 0.0
    labels_nf, _, _ = run([follower, leader], follow_angle=-1.0)
    assert lab(labels_nf, edges, 0, 1) == YLD and lab(labels_nf, edges, 1, 0) == GO


def test_following_on_a_curve_is_ignoring():
    r = 30.0
    arc = np.stack([r * np.sin(np.linspace(0, 2.5, 200)), r * (1 - np.cos(np.linspace(0, 2.5, 200)))], 1)
    follower = along(arc, 8.0)
    leader = along(arc[40:], 8.0)  # ~15 m ahead on the same bend
    labels, _, _ = run([follower, leader])
    assert labels.tolist() == [IGN, IGN]


def test_parallel_lanes_are_ignoring():
    for gap in (3.5, 3.0):
        a = line((0, 0), (10, 0))
        b = line((3, gap), (10, 0))
        c = line((-5, -gap), (12, 0))  # overtaking on the other side
        labels, times, _ = run([a, b, c])
        assert (labels == IGN).all()
        assert np.isnan(times).all()


def _merge(ramp_speed):
    main = line((-30, 0), (10, 0))  # at the merge point (0, 0) at t = 3
    ang = math.radians(40.0)
    start = -20.0 * np.array([math.cos(ang), math.sin(ang)])
    ramp = along([start, [0.0, 0.0], [200.0, 0.0]], ramp_speed)  # 20 m of ramp, then the main road
    return run([main, ramp])


def test_merge_first_to_reach_merge_point_goes():
    labels, _, edges = _merge(10.0)  # ramp car at the merge at t = 2, before the main car
    assert lab(labels, edges, 1, 0) == GO and lab(labels, edges, 0, 1) == YLD
    labels, _, edges = _merge(5.0)   # ramp car at the merge at t = 4, after the main car
    assert lab(labels, edges, 0, 1) == GO and lab(labels, edges, 1, 0) == YLD


def test_stationary_actor_in_path_goes_far_one_ignored():
    mover = line((0, 0), (10, 0))
    blocker = line((20, 0.5), (0, 0))  # standing 0.5 m off the mover's path
    aside = line((20, 5.0), (0, 0))    # standing 5 m off: no conflict
    labels, times, edges = run([mover, blocker, aside])
    assert lab(labels, edges, 1, 0) == GO and lab(labels, edges, 0, 1) == YLD
    assert lab(labels, edges, 0, 2) == IGN and lab(labels, edges, 2, 0) == IGN
    assert lab(labels, edges, 1, 2) == IGN
    # mover enters the 1.8 m disc around (20, 0.5) at x = 20 - sqrt(1.8^2 - 0.5^2)
    t_enter = (20.0 - math.sqrt(1.8 ** 2 - 0.5 ** 2)) / 10.0
    np.testing.assert_allclose(times[(edges[0] == 0) & (edges[1] == 1)][0], [t_enter, 0.0], atol=1e-9)


def test_missing_futures_unlabelled_or_partial():
    i = line((-20, 0), (10, 0))
    j = line((0, -40), (0, 10))
    k = line((5, 5), (1, 0))
    gone = line((50, 50), (0, 1))
    mask = np.ones((4, T), bool)
    mask[2, 1:] = False            # k: only its current position -> unlabelled
    mask[3, :] = False             # no future at all
    mask[1, 3:5] = False           # j: a hole, but the valid part still crosses i's path
    labels, _, edges = run([i, j, k, gone], mask=mask)
    for a in (2, 3):
        assert (labels[(edges[0] == a) | (edges[1] == a)] == -1).all()
    assert lab(labels, edges, 0, 1) == GO and lab(labels, edges, 1, 0) == YLD
    # a NaN where the mask says valid counts as missing
    p = np.stack([i, j])
    p[1, 1:] = np.nan
    out = label_interactions(p, np.ones((2, T), bool), np.tile([4.5, 1.8], (2, 1)), np.array([[0, 1], [1, 0]]))
    assert out.tolist() == [-1, -1]
    # self-edges and no edges
    assert run([i, j], edges=np.array([[0], [0]]))[0].tolist() == [-1]
    assert run([i, j], edges=np.zeros((2, 0), np.int64))[0].shape == (0,)


def _random_scene(rng, a=40, area=60.0):
    p0 = rng.uniform(-area / 2, area / 2, (a, 2))
    h = rng.uniform(-np.pi, np.pi, a)
    v = rng.uniform(0, 15, a)
    v[: a // 8] = 0.0
    w = rng.choice([0.0, 0.0, 0.3, -0.3], a)
    ht = h[:, None] + w[:, None] * TIMES
    vel = v[:, None, None] * np.stack([np.cos(ht), np.sin(ht)], -1)
    pos = p0[:, None] + np.concatenate([np.zeros((a, 1, 2)), np.cumsum(vel[:, :-1] * DT, 1)], 1)
    mask = rng.random((a, T)) > 0.1
    sizes = np.stack([rng.uniform(4, 6, a), rng.uniform(1.6, 2.6, a)], 1)
    ii, jj = np.nonzero(~np.eye(a, dtype=bool))
    perm = rng.permutation(ii.size)
    return pos, mask, sizes, np.stack([ii[perm], jj[perm]])


def test_labels_antisymmetric_on_random_scenes():
    rng = np.random.default_rng(5)
    seen = set()
    for _ in range(5):
        pos, mask, sizes, edges = _random_scene(rng)
        mask[0, 1:] = False  # one actor without a future
        labels = label_interactions(pos, mask, sizes, edges)
        index = {(int(i), int(j)): k for k, (i, j) in enumerate(edges.T)}
        rev = labels[[index[(int(j), int(i))] for i, j in edges.T]]
        swap = {GO: YLD, YLD: GO, IGN: IGN, -1: -1}
        assert all(swap[int(a)] == int(b) for a, b in zip(labels, rev))
        seen |= set(labels.tolist())
    assert seen == {-1, IGN, GO, YLD}


def _first_entry_brute(pa, ta, pb, tol, n=2000):
    """First time path a (valid points pa at times ta) is within tol of polyline pb."""
    for k in range(len(pa) - 1):
        s = np.linspace(0, 1, n + 1)
        pts = pa[k] + s[:, None] * (pa[k + 1] - pa[k])
        d = np.full(len(pts), np.inf)
        for m in range(len(pb) - 1):
            a, dd = pb[m], pb[m + 1] - pb[m]
            den = dd @ dd
            t = np.clip(((pts - a) @ dd) / den, 0, 1) if den > 0 else np.zeros(len(pts))
            d = np.minimum(d, np.linalg.norm(pts - a - t[:, None] * dd, axis=1))
        hit = np.flatnonzero(d <= tol)
        if hit.size:
            return ta[k] + s[hit[0]] * (ta[k + 1] - ta[k])
    return np.nan


def test_conflict_times_match_dense_brute_force():
    rng = np.random.default_rng(11)
    pos, mask, sizes, edges = _random_scene(rng, a=24, area=40.0)
    times = conflict_times(pos, mask, sizes, edges)
    checked = 0
    for k in rng.permutation(edges.shape[1])[:60]:
        i, j = edges[:, k]
        if mask[i].sum() < 2 or mask[j].sum() < 2:
            assert np.isnan(times[k]).all()
            continue
        tol = 0.5 * (sizes[i, 1] + sizes[j, 1])
        pi, ti = pos[i][mask[i]], TIMES[mask[i]]
        pj, tj = pos[j][mask[j]], TIMES[mask[j]]
        ref_i = _first_entry_brute(pi, ti, pj, tol)
        ref_j = _first_entry_brute(pj, tj, pi, tol)
        if np.isnan(ref_i):
            assert np.isnan(times[k]).all() and np.isnan(ref_j)
        else:
            # one brute-force sample: <= 1.5 s (a masked hole) / 2000
            np.testing.assert_allclose(times[k], [ref_i, ref_j], atol=1e-3)
            checked += 1
    assert checked >= 5


def test_bad_inputs_raise_clear_errors():
    p = np.zeros((2, T, 2))
    m = np.ones((2, T), bool)
    s = np.tile([4.5, 1.8], (2, 1))
    e = np.array([[0, 1], [1, 0]])
    with pytest.raises(ValueError, match="positions"):
        label_interactions(np.zeros((2, T)), m, s, e)
    with pytest.raises(ValueError, match="mask"):
        label_interactions(p, m[:, :3], s, e)
    with pytest.raises(ValueError, match="sizes"):
        label_interactions(p, m, s[:1], e)
    with pytest.raises(ValueError, match="edges"):
        label_interactions(p, m, s, np.array([[0, 2], [1, 0]]))
    with pytest.raises(ValueError, match="width"):
        label_interactions(p, m, np.array([[4.5, 0.0], [4.5, 1.8]]), e)
