"""Autolabeler v2: gap window, look-ahead, stop before the conflict point, same-lane followers."""
import math

import numpy as np
import pytest

from tgn_ros.interactions.autolabel import label_interactions
from tgn_ros.interactions.autolabel_v2 import GAP_WINDOW, label_interactions_v2, label_version_interactions
from tgn_ros.types import Interaction

IGN, GO, YLD = int(Interaction.IGNORING), int(Interaction.GOING), int(Interaction.YIELDING)
DT = 0.5
T = 25  # current state + 12 s look-ahead
TIMES = np.arange(T) * DT


def speed_profile(p0, heading, speeds):
    """(T, 2) positions from p0 along ``heading`` with per-step speeds (T - 1,) m/s."""
    s = np.concatenate([[0.0], np.cumsum(np.asarray(speeds, float) * DT)])
    d = np.array([math.cos(heading), math.sin(heading)])
    return np.asarray(p0, float) + s[:, None] * d


def random_tracks(rng, a_n, v_max, spread, stop_prob, max_stops, stop_steps, stop_speed):
    """(a_n, T, 2) straight tracks from random points in [-spread, spread]^2 with random headings
    and per-step speeds up to ``v_max``; up to ``max_stops`` slow runs (each with probability
    ``stop_prob``) of ``stop_steps`` (lo, hi) steps below ``stop_speed``."""
    paths = []
    for _ in range(a_n):
        speeds = rng.uniform(0.0, v_max, T - 1)
        for _ in range(max_stops):
            if rng.random() < stop_prob:
                k = int(rng.integers(0, T - 2))
                speeds[k:k + int(rng.integers(*stop_steps))] = rng.uniform(0.0, stop_speed)
        paths.append(speed_profile(rng.uniform(-spread, spread, 2), rng.uniform(-math.pi, math.pi), speeds))
    return np.stack(paths)


def const(p0, heading, v):
    return speed_profile(p0, heading, np.full(T - 1, v))


def pair_labels(a, b, headings=None, mask=None, **kw):
    p = np.stack([a, b])
    m = np.ones((2, T), bool) if mask is None else mask
    lab = label_interactions_v2(p, m, np.tile([4.5, 1.8], (2, 1)), np.array([[0, 1], [1, 0]]), DT,
                                headings=headings, **kw)
    return lab.tolist()


def test_crossing_inside_the_gap_window_first_arrival_goes():
    a = const([-20.0, 0.0], 0.0, 10.0)            # at the crossing (0, 0) at 2 s
    b = const([0.0, -30.0], math.pi / 2, 10.0)    # at 3 s: gap 1 s
    assert pair_labels(a, b, [0.0, math.pi / 2]) == [GO, YLD]
    assert pair_labels(b, a, [math.pi / 2, 0.0]) == [YLD, GO]


@pytest.mark.parametrize("b_start, want", [(-45.0, [-1, -1]),   # gap 2.5 s: ambiguous, unlabelled
                                           (-60.0, [IGN, IGN])])  # gap 4 s: the space used in turn
def test_long_gaps_are_not_interactions(b_start, want):
    a = const([-20.0, 0.0], 0.0, 10.0)
    b = const([0.0, b_start], math.pi / 2, 10.0)
    assert pair_labels(a, b, [0.0, math.pi / 2]) == want
    # v1 calls both GOING / YIELDING (any order within the horizon)
    p = np.stack([a, b])[:, :13]
    assert label_interactions(p, np.ones((2, 13), bool), np.tile([4.5, 1.8], (2, 1)),
                              np.array([[0, 1], [1, 0]]), DT).tolist() == [GO, YLD]


def test_waiting_before_the_crossing_for_the_whole_horizon_is_yielding():
    """b stands 6 m before a's path for the whole window while a passes: v1 IGNORING, v2 YIELDING."""
    a = const([-30.0, 0.0], 0.0, 10.0)
    b = np.tile([0.0, -6.0], (T, 1))
    assert pair_labels(a, b, [0.0, math.pi / 2]) == [GO, YLD]
    assert label_interactions(np.stack([a, b])[:, :13], np.ones((2, 13), bool), np.tile([4.5, 1.8], (2, 1)),
                              np.array([[0, 1], [1, 0]]), DT).tolist() == [IGN, IGN]
    # without a heading for the standing car the rule cannot aim its ray: no label from it
    assert pair_labels(a, b, None) == [IGN, IGN]


def test_creeping_short_of_a_crossing_path_is_yielding_not_going():
    """b creeps to 1.5 m short of a's path (within v1's corridor): v1 GOING for b, v2 YIELDING."""
    a = const([-40.0, 0.0], 0.0, 8.0)   # passes x = 0 at 5 s
    b = speed_profile([0.0, -3.0], math.pi / 2, np.r_[np.full(6, 0.5), np.zeros(T - 7)])  # stops at y = -1.5
    assert pair_labels(b, a, [math.pi / 2, 0.0]) == [YLD, GO]
    v1 = label_interactions(np.stack([b, a])[:, :13], np.ones((2, 13), bool), np.tile([4.5, 1.8], (2, 1)),
                            np.array([[0, 1], [1, 0]]), DT)
    assert v1.tolist() == [GO, YLD]


def test_look_ahead_sees_a_yield_completed_after_the_horizon():
    """b slows, waits 7 m short from 1.5 s to 7 s while a passes at 5 s, then crosses at ~8 s."""
    a = const([-50.0, 0.0], 0.0, 10.0)
    sp = np.r_[[8.0, 6.0, 2.0], np.zeros(11), np.full(T - 15, 4.0)]
    b = speed_profile([0.0, -15.0], math.pi / 2, sp)
    assert pair_labels(a, b, [0.0, math.pi / 2]) == [GO, YLD]
    # the same future cut at the 6 s horizon (positions after it masked): the wait is still seen
    m = np.ones((2, T), bool)
    m[:, 13:] = False
    assert pair_labels(a, b, [0.0, math.pi / 2], mask=m) == [GO, YLD]


def test_same_lane_follower_behind_a_turning_leader_is_ignoring():
    lead = np.concatenate([const([0.0, 0.0], 0.0, 6.0)[:5], np.zeros((T - 5, 2))])
    lead[5:] = lead[4] + np.outer(np.arange(1, T - 4) * 3.0, [0.0, 1.0])  # turns left at 2 s
    follow = const([-12.0, 0.0], 0.0, 6.0)
    assert pair_labels(follow, lead, [0.0, 0.0]) == [IGN, IGN]


def test_gap_window_and_versions():
    assert 1.0 <= GAP_WINDOW <= 3.0
    a = const([-20.0, 0.0], 0.0, 10.0)
    b = const([0.0, -30.0], math.pi / 2, 10.0)
    p = np.stack([a, b])
    args = (p, np.ones((2, T), bool), np.tile([4.5, 1.8], (2, 1)), np.array([[0, 1], [1, 0]]))
    assert label_version_interactions("v2", *args, dt=DT, headings=np.array([0.0, math.pi / 2])).tolist() == [GO, YLD]
    assert label_version_interactions("v1", *args, dt=DT).tolist() == [GO, YLD]
    with pytest.raises(ValueError, match="label version"):
        label_version_interactions("v3", *args)
    with pytest.raises(ValueError, match="gap_window"):
        label_interactions_v2(*args, dt=DT, gap_window=float("nan"))


def test_unusable_actors_and_empty_edges():
    a = const([-20.0, 0.0], 0.0, 10.0)
    b = const([0.0, -30.0], math.pi / 2, 10.0)
    m = np.ones((2, T), bool)
    m[1, 1:] = False
    assert pair_labels(a, b, [0.0, 1.0], mask=m) == [-1, -1]
    out = label_interactions_v2(np.stack([a, b]), np.ones((2, T), bool), np.tile([4.5, 1.8], (2, 1)),
                                np.zeros((2, 0), np.int64), DT)
    assert out.shape == (0,)


def test_build_dataset_labels_option_and_label_report(ci_bag, tmp_path, monkeypatch):
    """--labels v2 is stored in the manifest params (a v1 build of the folder rebuilds it); v2 labels
    take -1 for unlabelled pairs; the v1 / v2 report lists both label sets on the same samples."""
    import json

    from tgn_ros.config import PipelineConfig, RasterSpec
    from tgn_ros.training.dataset import GraphDataset
    from tgn_ros.training.dataset_report import main as report_main
    from tgn_ros.jobs import build_dataset
    from tgn_ros.jobs.build_dataset import build

    calls = []
    real = build_dataset._build_one
    monkeypatch.setattr(build_dataset, "_build_one", lambda *a: calls.append(a[4]) or real(*a))  # a[4]: labels
    cfg = PipelineConfig(raster=RasterSpec(resolution=2.0))
    out = tmp_path / "ds"
    m2 = build([str(ci_bag)], str(out), cfg, stride=2.0, workers=1, progress=False, labels="v2")
    assert m2["params"]["labels"] == "v2" and m2["complete"]
    build([str(ci_bag)], str(out), cfg, stride=2.0, workers=1, progress=False, labels="v2")  # resumed
    m1 = build([str(ci_bag)], str(out), cfg, stride=2.0, workers=1, progress=False)  # other labels: rebuilt
    assert "labels" not in m1["params"] and calls == ["v2", "v1"]
    with pytest.raises(ValueError, match="labels"):
        build([str(ci_bag)], str(out), cfg, stride=2.0, workers=1, progress=False, labels="v9")
    m = json.loads((out / "manifest.json").read_text())
    m["scenarios"][0]["split"] = "train"
    (out / "manifest.json").write_text(json.dumps(m))
    ds = GraphDataset(str(out), "train")
    assert len(ds) and all(set(np.unique(ds[i].edge_labels)) <= {-1, 0, 1, 2} for i in range(len(ds)))
    rep = tmp_path / "rep"
    assert report_main(["compare-labels", "--bags", str(ci_bag), "--out", str(rep), "--stride", "2.0"]) == 0
    text = (rep / "labels_v1_v2.md").read_text()
    assert "| unlabelled |" in text and "window (s)" in text and (rep / "labels_gaps.png").stat().st_size > 1000
    assert report_main(["compare-labels", "--bags", str(tmp_path / "none.mcap"), "--out", str(rep)]) == 2


def test_replay_metrics_score_the_same_labels_against_v1_and_v2():
    """A car standing 6 m before a passing car's path for 12 s, predicted YIELDING (and the other
    GOING): a false positive against the v1 labels (IGNORING), a hit against v2's."""
    from tgn_ros.evaluation.replay_metrics import compute_metrics, metrics_table
    from tgn_ros.evaluation.ground_truth import GroundTruth
    from tgn_ros.predictions import Predictions
    from tgn_ros.types import ObjectObservation

    a = const([-30.0, 0.0], 0.0, 10.0)
    b = np.tile([0.0, -6.0], (T, 1))
    obs = [ObjectObservation(tid, "car", float(t), float(p[0]), float(p[1]), yaw)
           for tid, path, yaw in (("a", a, 0.0), ("b", b, math.pi / 2)) for t, p in zip(TIMES, path)]
    pred = Predictions(0.0, "map", DT, ["a", "b"], np.stack([a[1:13], b[1:13]]), np.zeros((2, 12, 2)),
                       ["a", "b"], ["b", "a"], np.array([[0.1, 0.8, 0.1], [0.1, 0.1, 0.8]]), [], np.zeros((0, 3)), [])
    pred.current_poses = np.array([[a[0, 0], a[0, 1], 0.0], [b[0, 0], b[0, 1], math.pi / 2]])
    m = compute_metrics([pred], GroundTruth.build(obs), DT)
    v1, v2 = m["interactions"], m["interactions_v2"]
    assert v1["count"] == v2["count"] == 2
    assert v1["per_class"]["GOING"]["support"] == 0 and v1["per_class"]["GOING"]["precision"] == 0.0
    assert v2["per_class"]["GOING"]["precision"] == v2["per_class"]["YIELDING"]["recall"] == 1.0
    rows = dict(metrics_table(m))
    assert rows["  YIELDING P / R / F1, v2 labels (n=1)"] == "1.000 / 1.000 / 1.000"


def _wait_of(p, v, yaw, dt, horizon, stop_speed, stop_time):
    """Reference for ``_waits``, one actor: (wait position (2,), heading, start s, end s) of the
    longest wait starting within ``horizon``, or None."""
    idx = np.flatnonzero(v)
    if len(idx) < 2:
        return None
    pts = p[idx]
    t = idx * float(dt)
    step = np.hypot(*np.diff(pts, axis=0).T)
    spd = step / np.maximum(np.diff(t), 1e-9)
    slow = spd < stop_speed
    best = None
    k = 0
    while k < len(slow):
        if not slow[k]:
            k += 1
            continue
        m = k
        while m < len(slow) and slow[m]:
            m += 1
        t_s, t_e = t[k], t[m]
        if t_e - t_s >= stop_time and t_s <= horizon and (best is None or t_e - t_s > best[3] - best[2]):
            best = (k, m, t_s, t_e)
        k = m
    if best is None:
        return None
    k, _, t_s, t_e = best
    p_w = pts[k]
    # heading at the wait: chord of the last 2 m driven before it, else the current yaw
    back = np.cumsum(np.concatenate([[0.0], step[:k][::-1]]))
    if back[-1] >= 2.0:
        q = pts[:k + 1][::-1][int(np.searchsorted(back, 2.0))]
        h = math.atan2(p_w[1] - q[1], p_w[0] - q[0])
    elif yaw is not None and math.isfinite(float(yaw)):
        h = float(yaw)
    else:
        return None
    return p_w, h, t_s, t_e


def _stop_rule_per_edge(pos, valid, yaw, tol, i_e, j_e, dt, horizon, stop_speed, stop_time, stop_distance,
                        follow_angle, min_path_length):
    """Reference for ``_stop_rule``: the ray test edge by edge, segment list by segment list."""
    from tgn_ros.interactions.autolabel_geometry import segment_distance
    out = np.zeros((len(i_e), 2), bool)
    t_n = valid.shape[1]
    times = np.arange(t_n) * float(dt)
    for a in range(valid.shape[0]):
        w = _wait_of(pos[a], valid[a], None if yaw is None else yaw[a], dt, horizon, stop_speed, stop_time)
        if w is None:
            continue
        p_w, h_w, t_s, t_e = w
        rd = stop_distance * np.array([math.cos(h_w), math.sin(h_w)])
        for col, waiter, other in ((0, i_e, j_e), (1, j_e, i_e)):
            for e in np.flatnonzero(waiter == a):
                b = int(other[e])
                pb, tb = pos[b, valid[b]], times[valid[b]]
                if b == a or len(pb) < 2:
                    continue
                seg = pb[1:] - pb[:-1]
                sl = np.hypot(seg[:, 0], seg[:, 1])
                if not (sl > 1e-6).any() or sl.sum() < min_path_length:
                    continue
                k = len(seg)
                dist, _, sb = segment_distance(np.repeat(p_w[None], k, 0), np.repeat(rd[None], k, 0), pb[:-1], seg)
                t_hit = tb[:-1] + sb * (tb[1:] - tb[:-1])
                dh = np.abs((np.arctan2(seg[:, 1], seg[:, 0]) - h_w + np.pi) % (2 * np.pi) - np.pi)
                out[e, col] = bool(((sl > 1e-6) & (dist <= tol[e]) & (t_hit >= t_s) & (t_hit <= t_e)
                                    & (dh > follow_angle)).any())
    return out


def test_stop_rule_matches_the_per_edge_reference():
    """The vectorised stop rule equals the edge-by-edge ray test on random scenes with waits,
    crossings and gaps in the tracks (and finds waits there, so the comparison is not vacuous)."""
    from tgn_ros.interactions.autolabel_v2 import _stop_rule
    rng = np.random.default_rng(7)
    found = 0
    for _ in range(40):
        a_n = int(rng.integers(2, 12))
        pos = random_tracks(rng, a_n, 12.0, 12.0, 0.6, 1, (4, 12), 0.5)  # waits of 2-6 s
        valid = rng.random((a_n, T)) > 0.15
        valid[rng.random(a_n) < 0.2, :] = False  # whole tracks missing
        yaw = rng.uniform(-math.pi, math.pi, a_n)
        e = np.array([(i, j) for i in range(a_n) for j in range(a_n) if rng.random() < 0.8]).T
        tol = np.full(e.shape[1], 1.8)
        args = (pos, valid, yaw, tol, e[0], e[1], DT, 6.0, 1.0, 1.5, 10.0, math.radians(30.0), 0.5)
        got = _stop_rule(*args)
        np.testing.assert_array_equal(got, _stop_rule_per_edge(*args))
        found += int(got.sum())
    assert found > 10


def test_same_lane_pairs_skipped_before_the_analysis_get_the_full_analysis_labels():
    """With headings, the pairs in one lane now are set IGNORING before the conflict analysis;
    the labels equal those of the full analysis (which runs when diagnostics are asked for) on
    random scenes with convoys, crossings, waits and gaps in the tracks."""
    rng = np.random.default_rng(11)
    seen = {IGN: 0, GO: 0, YLD: 0, -1: 0}
    for _ in range(30):
        paths, yaw = [], []
        for lane in range(int(rng.integers(1, 4))):  # convoys: same heading, one behind the other
            h = rng.uniform(-math.pi, math.pi)
            d = np.array([math.cos(h), math.sin(h)])
            base = rng.uniform(-15, 15, 2)
            for k in range(int(rng.integers(1, 5))):
                speeds = rng.uniform(0.0, 10.0, T - 1)
                if rng.random() < 0.4:
                    speeds[int(rng.integers(0, 10)):][:8] = 0.0
                paths.append(speed_profile(base - 8.0 * k * d, h, speeds))
                yaw.append(h)
        pos = np.stack(paths)
        a_n = len(pos)
        valid = rng.random((a_n, T)) > 0.1
        e = np.array([(i, j) for i in range(a_n) for j in range(a_n) if i != j or rng.random() < 0.2]).T
        if e.size == 0:
            continue
        sizes = np.tile([4.5, 1.8], (a_n, 1))
        fast = label_interactions_v2(pos, valid, sizes, e, DT, headings=np.array(yaw))
        full = label_interactions_v2(pos, valid, sizes, e, DT, headings=np.array(yaw), diagnostics={})
        np.testing.assert_array_equal(fast, full)
        for v in fast.tolist():
            seen[v] += 1
    assert min(seen.values()) > 0, seen


def test_waits_match_the_per_actor_reference():
    """``_waits`` (all actors at once) gives the reference's wait of each actor: position,
    heading, start and end, on random tracks with stops, creeping, gaps and missing yaws."""
    from tgn_ros.interactions.autolabel_v2 import _packed_steps, _waits
    rng = np.random.default_rng(5)
    n_wait = 0
    for _ in range(30):
        a_n = int(rng.integers(1, 15))
        pos = random_tracks(rng, a_n, 10.0, 20.0, 0.5, 2, (1, 10), 1.2)  # stops and crawls of various lengths
        valid = rng.random((a_n, T)) > 0.15
        yaw = np.where(rng.random(a_n) < 0.2, np.nan, rng.uniform(-math.pi, math.pi, a_n))
        packed, p_times, count, _, sl, slow = _packed_steps(pos, valid, DT, 1.0)
        has, w_pos, head, t_s, t_e = _waits(packed, p_times, count, sl, slow, yaw, 6.0, 1.5)
        for a in range(a_n):
            want = _wait_of(pos[a], valid[a], yaw[a], DT, 6.0, 1.0, 1.5)
            assert has[a] == (want is not None)
            if want is not None:
                n_wait += 1
                np.testing.assert_array_equal(w_pos[a], want[0])
                assert (head[a], t_s[a], t_e[a]) == tuple(want[1:])
    assert n_wait > 30


def test_pairs_out_of_reach_and_reverse_edges_get_the_full_analysis_labels():
    """Without diagnostics the analysis skips pairs whose paths never come within reach, labels
    one edge per unordered pair (its reverse the converse) and finds rule 3's tight conflicts
    from the corridor analysis' distances; the labels equal the full analysis' (which runs every
    rule on every edge when diagnostics are asked for) on random scenes with crossings, waits,
    gaps, duplicate and self edges, narrow and wide actors, pairs near and far."""
    rng = np.random.default_rng(23)
    seen = {IGN: 0, GO: 0, YLD: 0, -1: 0}
    for trial in range(40):
        a_n = int(rng.integers(2, 16))
        pos = random_tracks(rng, a_n, 12.0, float(rng.choice([10.0, 40.0, 120.0])), 0.6, 2, (2, 10), 0.8)
        valid = rng.random((a_n, T)) > 0.1
        valid[rng.random(a_n) < 0.1, 1:] = False  # actors with one valid position
        sizes = np.stack([rng.uniform(0.5, 12.0, a_n), rng.choice([0.3, 0.6, 1.8, 2.6], a_n)], axis=1)
        e = np.array([(i, j) for i in range(a_n) for j in range(a_n) if rng.random() < 0.7] + [(0, 1), (0, 1)]).T
        yaw = None if trial % 3 == 0 else rng.uniform(-math.pi, math.pi, a_n)
        fast = label_interactions_v2(pos, valid, sizes, e, DT, headings=yaw)
        full = label_interactions_v2(pos, valid, sizes, e, DT, headings=yaw, diagnostics={})
        np.testing.assert_array_equal(fast, full)
        for v in fast.tolist():
            seen[v] += 1
    assert min(seen.values()) > 20, seen


def test_tight_conflicts_from_the_corridor_analysis_equal_an_analysis_at_the_conflict_distance():
    """``analyse_pairs(..., tight_tolerance=d)`` flags the pairs that an analysis at tolerance d
    finds in conflict (finite entry times both ways), on random scenes with near misses,
    crossings and actors narrower than d."""
    from tgn_ros.interactions.autolabel import analyse_pairs
    rng = np.random.default_rng(29)
    n_tight = n_loose = 0
    for _ in range(30):
        a_n = int(rng.integers(2, 14))
        pos = random_tracks(rng, a_n, 10.0, 15.0, 0.3, 1, (2, 6), 0.8)
        valid = rng.random((a_n, T)) > 0.1
        sizes = np.stack([np.full(a_n, 4.5), rng.choice([0.2, 0.8, 1.8, 2.6], a_n)], axis=1)
        e = np.array([(i, j) for i in range(a_n) for j in range(a_n)]).T
        for d in (0.5, 1.2):
            args = (pos, valid, sizes, e, DT)
            rest = (math.radians(30.0), 0.05, 0.5, 1.0)
            lab, times, tight = analyse_pairs(*args, None, *rest, d)
            want = np.all(np.isfinite(analyse_pairs(*args, d, *rest)[1]), axis=1)
            np.testing.assert_array_equal(tight, want)
            lab0, times0 = analyse_pairs(*args, None, *rest)
            np.testing.assert_array_equal(lab, lab0)
            np.testing.assert_array_equal(times, times0)
            near = np.all(np.isfinite(times0), axis=1)
            n_tight += int(tight.sum())
            n_loose += int((near & ~tight).sum())
    assert n_tight > 50 and n_loose > 50, (n_tight, n_loose)


def test_the_two_directions_of_a_pair_get_converse_labels():
    """Rule 1 (one lane now) judges a pair once, in the rear actor's frame: (i, j) and (j, i) get
    converse labels also where the two yaws differ and the lateral offset lies within the
    corridor in one actor's frame and outside it in the other's (the case that made them differ),
    and on random scenes of close pairs with waits and crossings."""
    conv = {IGN: IGN, GO: YLD, YLD: GO, -1: -1}
    # j 6 m ahead of i and 1.2 m to the side of i's heading, turned 20 degrees towards i's lane: the
    # offset is 1.2 m in i's frame (within the 1.8 m corridor), 3.2 m in j's
    h_j = math.radians(20.0)
    i_path = const((0.0, 0.0), 0.0, 8.0)
    j_path = const((6.0, -1.2), h_j, 2.0)
    yaw = np.array([0.0, h_j])
    assert pair_labels(i_path, j_path, headings=yaw) == [IGN, IGN]  # i is behind: its frame
    assert pair_labels(j_path, i_path, headings=yaw[::-1]) == [IGN, IGN]
    rng = np.random.default_rng(31)
    checked = labelled = 0
    for _ in range(40):
        a_n = int(rng.integers(2, 10))
        pos = random_tracks(rng, a_n, 10.0, 8.0, 0.5, 1, (2, 8), 0.8)
        base = rng.uniform(-math.pi, math.pi)
        yaw = base + rng.uniform(-0.5, 0.5, a_n)  # similar yaws: rule 1 is in play
        valid = rng.random((a_n, T)) > 0.1
        e = np.array([(i, j) for i in range(a_n) for j in range(a_n) if i != j]).T
        lab = label_interactions_v2(pos, valid, np.tile([4.5, 1.8], (a_n, 1)), e, DT, headings=yaw)
        at = {(int(i), int(j)): int(v) for i, j, v in zip(e[0], e[1], lab)}
        for (i, j), v in at.items():
            assert at[(j, i)] == conv[v], ((i, j), v, at[(j, i)])
            checked += 1
            labelled += v in (GO, YLD)
    assert checked > 500 and labelled > 20, (checked, labelled)
