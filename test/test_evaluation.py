"""Evaluation library: kinematic baselines, samples against ground truth, subset metrics."""
import math

import numpy as np
import pytest

from tgn_ros.evaluation.ground_truth import GroundTruth
from tgn_ros.evaluation.kinematic import constant_acceleration, constant_velocity, ctrv
from tgn_ros.evaluation.samples import collect_samples, concat
from tgn_ros.evaluation.replay_metrics import compute_metrics, write_metrics
from tgn_ros.evaluation.subsets import markdown_table, subset_band_metrics, subset_masks, subset_metrics
from tgn_ros.predictions import Predictions
from tgn_ros.types import ObjectObservation

DT = 0.5


def test_constant_velocity_and_acceleration():
    p0, p1 = np.array([[10.0, 0.0]]), np.array([[5.0, 0.0]])
    cv = constant_velocity(p0, p1, 12, DT)
    np.testing.assert_allclose(cv[0, :, 0], 10 + 10 * DT * np.arange(1, 13))
    # braking 10 -> 8 m/s in 0.5 s (a = -4 m/s^2): stops after 2 s, 10 + 8 * 2 - 4 * 4 / 2 = 18 m
    ca = constant_acceleration(p0, np.array([[6.0, 0.0]]), np.array([[1.0, 0.0]]), np.array([True]), 12, DT)
    np.testing.assert_allclose(ca[0, -1], [18.0, 0.0], atol=1e-9)
    assert (np.diff(ca[0, :, 0]) >= -1e-12).all()  # never reverses


def test_ctrv_follows_a_circle():
    r, w = 20.0, 0.2  # 4 m/s on a circle of 20 m
    ang = lambda t: w * t
    pos = lambda t: np.array([[r * math.sin(ang(t)), r - r * math.cos(ang(t))]])
    pred = ctrv(pos(0.0), pos(-DT), pos(-2 * DT), np.array([True]), 12, DT)
    truth = np.concatenate([pos(DT * k) for k in range(1, 13)])
    # speed from the chord is slightly short of the arc: within 0.1 m after 6 s
    assert np.linalg.norm(pred[0] - truth, axis=1).max() < 0.1


def _gt(tracks):
    obs = []
    for tid, (speed, stop) in tracks.items():
        for k in range(0, 200):
            t = 100.0 + 0.1 * k
            x = speed * min(t - 100.0, stop)
            obs.append(ObjectObservation(tid, "car", t, x, 5.0 * int(tid), 0.0))
    return GroundTruth.build(obs)


def _pred(stamp, ids, gt, offset, lateral=0.0):
    a = len(ids)
    pos = np.zeros((a, 12, 2))
    for i, tid in enumerate(ids):
        pos[i], _ = gt.positions_at(tid, stamp + DT * np.arange(1, 13))
    pos[:, :, 0] += offset
    pos[:, :, 1] += lateral
    return Predictions(stamp, "map", DT, list(ids), pos, np.zeros_like(pos), [], [], np.zeros((0, 3)), [],
                       np.zeros((0, 3)), [])


def test_samples_subsets_and_baselines():
    gt = _gt({"1": (10.0, 99.0), "2": (0.0, 0.0), "3": (10.0, 4.0)})  # moving, standing, braking at 104 s
    preds = [_pred(102.0, ["1", "2", "3"], gt, 0.5), _pred(102.5, ["1", "2", "3"], gt, 0.5)]
    s = collect_samples(preds, gt, "m", element_xy=np.array([[20.0, 5.0]]))
    assert len(s) == 6 and s.scored.all()
    np.testing.assert_allclose(s.speed, [10, 0, 10] * 2, atol=1e-6)
    masks = subset_masks(s)
    assert masks["stationary"].tolist() == [False, True, False] * 2
    assert masks["speed change"].tolist() == [False, False, True] * 2
    m = subset_metrics(s)
    assert abs(m["all"]["m"]["ade"] - 0.5) < 1e-6 and abs(m["all"]["m"]["fde"] - 0.5) < 1e-6
    assert m["moving"]["constant velocity"]["ade"] > 1.0     # the braking car
    assert m["stationary"]["constant velocity"]["ade"] < 1e-6 and m["stationary"]["m"]["within_1m"] == 1.0
    lines = markdown_table(m)
    assert any(l.startswith("| all | m | 6 | 0.500 |") for l in lines)


def test_concat_and_merge_keep_cycles_aligned_across_models():
    """Scene ids follow the cycles of each recording, whatever cycles a model left empty, so
    ``merge_models`` pairs the same samples of every model."""
    from tgn_ros.jobs.real_eval import merge_models

    gt = _gt({"1": (10.0, 99.0), "2": (0.0, 0.0)})
    empty = Predictions.empty(102.0)
    a = [_pred(102.0, ["1", "2"], gt, 0.5), _pred(102.5, ["1", "2"], gt, 0.5)]
    b = [empty, _pred(102.5, ["1", "2"], gt, 1.0)]             # no actors in the first cycle
    sa = [collect_samples(a, gt, "a", recording="r1"), collect_samples(a, gt, "a", recording="r2")]
    sb = [collect_samples(b, gt, "b", recording="r1"), collect_samples(a, gt, "b", recording="r2")]
    ca, cb = concat(sa), concat(sb)
    assert ca.num_scenes == cb.num_scenes == 4
    assert ca.scene.tolist() == [0, 0, 1, 1, 2, 2, 3, 3] and cb.scene.tolist() == [1, 1, 2, 2, 3, 3]
    m = merge_models({"a": ca, "b": cb})
    assert len(m) == 6 and m.scene.tolist() == [1, 1, 2, 2, 3, 3]
    np.testing.assert_allclose(m.pred["a"][:2, :, 0] + 0.5, m.pred["b"][:2, :, 0])
    assert set(m.pred) == {"a", "b", "constant velocity", "constant acceleration", "CTRV"}


def test_merge_models_keeps_every_models_modes():
    """A K-mode model's modes (``best_of(name)`` paths with confidences) survive ``merge_models``
    and ``concat``, on the shared samples, and give its own best-of-paths row."""
    from tgn_ros.evaluation.samples import best_of
    from tgn_ros.evaluation.subsets import subset_metrics
    from tgn_ros.jobs.real_eval import merge_models

    gt = _gt({"1": (10.0, 99.0), "2": (0.0, 0.0)})
    preds = []
    for t in (102.0, 102.5):
        p = _pred(t, ["1", "2"], gt, 2.0)
        p.mode_positions = np.stack([p.positions, p.positions - [2.0, 0.0]], axis=1)
        p.mode_probs = np.array([[0.7, 0.3], [0.9, 0.1]])
        preds.append(p)
    single = [_pred(102.5, ["1", "2"], gt, 1.0)]
    sk = concat([collect_samples(preds, gt, "k2", recording="r")])
    s1 = concat([collect_samples([Predictions.empty(102.0)] + single, gt, "one", recording="r")])
    m = merge_models({"one": s1, "k2": sk})
    assert len(m) == 2 and m.paths[best_of("k2")].shape == (2, 2, 12, 2)
    np.testing.assert_allclose(m.confidences[best_of("k2")], [[0.7, 0.3], [0.9, 0.1]])
    rows = subset_metrics(m)["all"]
    assert rows[best_of("k2")]["ade"] == pytest.approx(0.0, abs=1e-9) and rows["k2"]["ade"] == pytest.approx(2.0)


def test_subsets_by_speed_band_with_constant_velocity_beside():
    """Car 1 at 12 m/s, car 2 standing, car 3 at 12 m/s braking to a stop at 104 s: predicted 1 m to
    the left of every true path; constant velocity overshoots the braking car."""
    gt = _gt({"1": (12.0, 99.0), "2": (0.0, 0.0), "3": (12.0, 4.0)})
    s = collect_samples([_pred(102.0, ["1", "2", "3"], gt, 0.0, lateral=1.0)], gt, "m")
    b = subset_band_metrics(s)
    assert b["moving"]["10-15"]["m"]["n"] == 2 and b["moving"]["0-1"]["m"]["n"] == 0
    assert b["all"]["0-1"]["m"]["n"] == 1 and b["stationary"]["0-1"]["m"]["n"] == 1
    assert b["moving"]["10-15"]["m"]["cross"] == pytest.approx(1.0)
    assert b["moving"]["10-15"]["m"]["along"] == pytest.approx(0.0, abs=1e-9)
    cv = b["speed change"]["10-15"]["constant velocity"]
    # the braking car stops at 48 m; constant velocity at 12 m/s is at 24 + 72 = 96 m after 6 s
    assert cv["n"] == 1 and cv["along"] == pytest.approx(48.0, abs=1e-6) and cv["cross"] == pytest.approx(0.0)


def test_replay_metrics_add_speed_bands_and_keep_their_lines(tmp_path):
    gt = _gt({"1": (12.0, 99.0), "2": (0.0, 0.0)})
    m = compute_metrics([_pred(102.0, ["1", "2"], gt, 0.0, lateral=1.0)], gt, DT)
    assert m["ade"] == pytest.approx(1.0) and m["speed_bands"]["10-15"]["model"]["cross"] == pytest.approx(1.0)
    assert m["speed_bands"]["0-1"]["constant velocity"]["n"] == 1
    _, md = write_metrics(m, str(tmp_path))
    text = open(md).read()
    assert "| ADE @ 6 s (m), model / constant velocity | 1.000 / 0.000 |" in text
    assert "| all | 10-15 | model | 1 | 1.000 / 1.000 | 0.000 / 0.000 |" in text


def test_real_eval_scores_interactions_as_replay_metrics_do(ci_sim_dir, tmp_path):
    """tgn real-eval's interaction figures are the replay metrics' of the same cycles (the one
    evaluation library), per label version, in eval.json and the table."""
    import json

    from msg_adapters.scenario import read_scenario

    from tgn_ros.evaluation.replay_metrics import compute_metrics
    from tgn_ros.evaluation.runner import load_any_model, predict_record
    from tgn_ros.jobs.real_eval import find_bags, main
    from tgn_ros.paths import DEFAULT_MODEL, package_data_path

    out = tmp_path / "out"
    assert main(["--data", str(ci_sim_dir), "--split", "all", "--out", str(out), "--no-progress"]) == 0
    doc = json.loads((out / "eval.json").read_text())
    got = doc["interactions"]["shipped"]
    bags = find_bags(str(ci_sim_dir), "all")
    assert len(bags) == 1
    rec = read_scenario(bags[0])
    preds = predict_record(rec, load_any_model(package_data_path(DEFAULT_MODEL)))
    want = compute_metrics(preds, GroundTruth.from_events(rec.events, rec.true_lights), preds[0].dt)
    for key in ("interactions", "interactions_v2"):
        assert got[key]["count"] == want[key]["count"] > 0
        assert got[key]["confusion"] == want[key]["confusion"]
    table = (out / "eval_table.md").read_text()
    assert "| shipped | v1 |" in table and "| shipped | v2 |" in table
    rev = doc["reverse_pairs"]["shipped"]                                  # both directions' labels converses
    assert rev == want["reverse_pairs"] and rev["pairs"] > 0 and rev["converse"] == rev["pairs"]
    assert f"shipped: {rev['pairs']} of {rev['pairs']}." in table
    n = doc["scored_samples"]
    assert f"| all | all speeds | shipped | {n} |" in table                  # the band table, CV beside
    bands = doc["speed_bands"]["all"]
    assert sum(b["shipped"]["n"] for k, b in bands.items() if k != "all speeds") == n
    assert bands["all speeds"]["constant velocity"]["ade"] == pytest.approx(doc["metrics"]["all"]["constant velocity"]["ade"])
    several = doc["multimodal"]                                             # several futures: the shipped model's K
    k = load_any_model(package_data_path(DEFAULT_MODEL)).model_config.modes
    assert several["shipped"]["k"] == k and several["shipped"]["count"] == n
    assert several["shipped"]["min_ade"] <= doc["metrics"]["all"]["shipped"]["ade"] + 1e-9
    assert several["shipped"]["ade"] == pytest.approx(doc["metrics"]["all"]["shipped"]["ade"])
    assert "Several futures" in table and f"| shipped | {k} | {n} | " in table


def _circle_gt(radius=30.0, speed=8.0, cls="car"):
    """Track "c" driving counter-clockwise on a circle about (0, 0) from (radius, 0), 0.1 s steps."""
    obs = []
    for k in range(0, 200):
        t = 100.0 + 0.1 * k
        a = speed * (t - 100.0) / radius
        obs.append(ObjectObservation("c", cls, t, radius * math.cos(a), radius * math.sin(a), a + math.pi / 2))
    return obs


def _lane_map():
    """A straight lane along y = 5 (x from -50 to 400) and a full circle of radius 30 about (0, 0)."""
    from tgn_ros.scene.builtin_scene import offset_polyline
    from tgn_ros.scene.map_format import Lane, MapData

    def lane(lid, c, succ=()):
        return Lane(lid, c, offset_polyline(c, 1.75), offset_polyline(c, -1.75), True, True, True, successors=list(succ))

    a = np.linspace(0.0, 2 * math.pi, 241)
    circle = np.stack([30.0 * np.cos(a), 30.0 * np.sin(a)], axis=1)
    straight = np.stack([np.linspace(-50.0, 400.0, 91), np.full(91, 5.0)], axis=1)
    return MapData("test", "map", lanes=[lane("s", straight), lane("c", circle, ["c"])], lane_graph="source")


def test_map_based_baseline_follows_the_lane_beside_the_kinematic_ones():
    """On a straight lane the map-based baseline is constant velocity (within 0.1 m); on a curved
    lane it follows the curve, where constant velocity leaves it; the best of paths is never worse
    than the most likely path."""
    from tgn_ros.evaluation.map_baseline import MAP_BASED, MAP_BASED_BEST, map_predictor

    obs = [o for o in _circle_gt()]
    for k in range(200):
        obs.append(ObjectObservation("1", "car", 100.0 + 0.1 * k, 10.0 * 0.1 * k, 5.0, 0.0))
    gt = GroundTruth.build(obs)
    preds = [_pred(102.0, ["1", "c"], gt, 0.5), _pred(102.5, ["1", "c"], gt, 0.5)]
    s = collect_samples(preds, gt, "m", map_predictor=map_predictor(_lane_map(), 12, DT))
    assert set(s.pred) == {"m", "constant velocity", "constant acceleration", "CTRV", MAP_BASED}
    assert s.paths[MAP_BASED_BEST].shape[0] == 4 and s.paths[MAP_BASED_BEST].shape[2:] == (12, 2)
    straight = np.array(s.actor_ids) == "1"
    np.testing.assert_allclose(s.pred[MAP_BASED][straight], s.pred["constant velocity"][straight], atol=0.1)
    err = lambda name: np.hypot(*(s.pred[name] - s.gt).transpose(2, 0, 1)).mean(axis=1)  # (S,) ADE
    assert (err(MAP_BASED)[~straight] < 0.5).all() and (err("constant velocity")[~straight] > 3.0).all()
    m = subset_metrics(s)
    assert m["all"][MAP_BASED]["n"] == m["all"][MAP_BASED_BEST]["n"] == 4
    assert m["all"][MAP_BASED_BEST]["ade"] <= m["all"][MAP_BASED]["ade"] + 1e-12
    assert math.isnan(m["all"][MAP_BASED_BEST]["collision_rate"])
    lines = markdown_table(m)
    assert any(l.startswith(f"| all | {MAP_BASED_BEST} | 4 | ") for l in lines)
    b = subset_band_metrics(s)
    assert b["all"]["6-10"][MAP_BASED]["n"] == 2 and b["all"]["6-10"][MAP_BASED_BEST]["n"] == 2


def test_best_of_paths_rows_hand_computed():
    """Two paths per sample: path 0 1 m left of the true path at every step (ADE 1, FDE 1), path 1
    3 m left but on the true end point (ADE 2.75, FDE 0): minADE 1 and minFDE 0, each on its own."""
    from tgn_ros.evaluation.map_baseline import MAP_BASED_BEST

    gt = _gt({"1": (10.0, 99.0), "2": (10.0, 99.0)})
    s = collect_samples([_pred(102.0, ["1", "2"], gt, 0.0)], gt, "m")
    shift = np.zeros((12, 2))
    shift[:, 1] = 3.0
    shift[-1, 1] = 0.0
    s.paths = {MAP_BASED_BEST: np.stack([s.gt + [0.0, 1.0], s.gt + shift], axis=1)}  # (2, 2, 12, 2)
    r = subset_metrics(s)["all"][MAP_BASED_BEST]
    assert r["n"] == 2 and r["ade"] == pytest.approx(1.0) and r["fde"] == pytest.approx(0.0)
    assert r["within_1m"] == 1.0
    band = subset_band_metrics(s)["all"]["10-15"][MAP_BASED_BEST]
    assert band["ade"] == pytest.approx(1.0) and band["fde"] == pytest.approx(0.0)
    assert band["cross"] == pytest.approx(0.0, abs=1e-9)  # of the min-FDE path, at its last step
    assert band["error_by_step"] == pytest.approx([1.0] * 12)  # the min-ADE path's steps


def test_pedestrian_and_cyclist_samples_get_their_own_rows():
    """Tracks of other classes: the baselines at every cycle where they are observed; a car is not one
    of them; the class table shows map_based beside constant velocity."""
    from tgn_ros.evaluation.map_baseline import MAP_BASED, MAP_BASED_BEST, OTHER_CLASSES, map_predictor
    from tgn_ros.evaluation.samples import collect_class_samples
    from tgn_ros.evaluation.subsets import class_table

    obs = []
    for k in range(200):
        t = 100.0 + 0.1 * k
        obs.append(ObjectObservation("p", "pedestrian", t, 100.0, -20.0 + 1.5 * 0.1 * k, math.pi / 2))
        obs.append(ObjectObservation("car", "car", t, 10.0 * 0.1 * k, 5.0, 0.0))
    gt = GroundTruth.build(obs)
    mp = map_predictor(_lane_map(), 12, DT)
    ped = collect_class_samples(gt, [101.0, 102.0, 115.0], OTHER_CLASSES["pedestrian"], DT, 12, "r", mp)
    assert ped.actor_ids == ["p", "p", "p"] and ped.scene.tolist() == [0, 1, 2] and ped.num_scenes == 3
    assert ped.scored.tolist() == [True, True, False]  # at 115 s the track ends within the 6 s
    # no crosswalk: straight at constant velocity, the one path
    np.testing.assert_allclose(ped.pred[MAP_BASED], ped.pred["constant velocity"], atol=1e-9)
    bikes = collect_class_samples(gt, [101.0], OTHER_CLASSES["cyclist"], DT, 12, "r", mp)
    assert len(bikes) == 0 and MAP_BASED_BEST in bikes.paths
    lines = class_table({"pedestrian": ped, "cyclist": bikes}, ["constant velocity", MAP_BASED, MAP_BASED_BEST])
    assert "| pedestrian | all | map_based | 2 | " in "\n".join(lines)
    assert "| pedestrian | all | constant velocity | 2 | " in "\n".join(lines)
    assert not any("| cyclist |" in l for l in lines)
    assert class_table({"cyclist": bikes}, [MAP_BASED]) == ["No cyclist track with a full 6 s future."]


def test_replay_metrics_with_the_map_add_map_based_lines_and_keep_the_others(tmp_path):
    from tgn_ros.evaluation.replay_metrics import metrics_table

    gt = _gt({"1": (12.0, 99.0), "2": (0.0, 0.0)})
    preds = [_pred(102.0, ["1", "2"], gt, 0.0, lateral=1.0)]
    plain = compute_metrics(preds, gt, DT)
    m = compute_metrics(preds, gt, DT, map_data=_lane_map())
    # car 1 on the straight lane (y = 5): map_based is constant velocity there; car 2 stands
    assert m["map_based"]["ade"] == pytest.approx(m["constant_velocity"]["ade"], abs=0.1)
    assert m["map_based_best"]["ade"] <= m["map_based"]["ade"] + 1e-12
    rows_plain, rows = dict(metrics_table(plain)), dict(metrics_table(m))
    assert all(rows[k] == v for k, v in rows_plain.items())
    assert "ADE @ 6 s (m), map_based most likely / best of paths" in rows
    _, md = write_metrics(m, str(tmp_path))
    text = open(md).read()
    assert "| all | 10-15 | map_based | 1 | " in text and "| all | 10-15 | model | 1 | 1.000 / 1.000 |" in text


def test_merge_models_keeps_the_map_based_baseline_of_the_first_model():
    from tgn_ros.evaluation.map_baseline import MAP_BASED, MAP_BASED_BEST, map_predictor
    from tgn_ros.jobs.real_eval import merge_models

    gt = _gt({"1": (10.0, 99.0), "2": (0.0, 0.0)})
    mp = map_predictor(_lane_map(), 12, DT)
    a = collect_samples([_pred(102.0, ["1", "2"], gt, 0.5)], gt, "a", recording="r", map_predictor=mp)
    b = collect_samples([_pred(102.0, ["2"], gt, 1.0)], gt, "b", recording="r")
    m = merge_models({"a": a, "b": b})
    assert m.actor_ids == ["2"] and set(m.pred) == {"a", "b", "constant velocity", "constant acceleration", "CTRV",
                                                    MAP_BASED}
    np.testing.assert_allclose(m.pred[MAP_BASED], a.pred[MAP_BASED][1:])
    np.testing.assert_allclose(m.paths[MAP_BASED_BEST], a.paths[MAP_BASED_BEST][1:], equal_nan=True)


def test_replay_metrics_score_every_mode_of_a_k_mode_model(tmp_path):
    """Predictions with K = 2 modes: the most likely path 3 m to the side (0.6), the other on the
    truth (0.4): ADE 3 m, minADE 0, no miss, brier-minFDE 0.6^2, deviation 0 for the moving car
    only; constant velocity K = 1 beside; the table of several futures in metrics.md."""
    gt = _gt({"1": (12.0, 99.0), "2": (0.0, 0.0)})
    p = _pred(102.0, ["1", "2"], gt, 0.0)
    truth = p.positions.copy()
    p.positions[:, :, 1] += 3.0
    p.mode_positions = np.stack([p.positions, truth], axis=1)
    p.mode_probs = np.array([[0.6, 0.4], [0.6, 0.4]])
    m = compute_metrics([p], gt, DT)
    assert m["ade"] == pytest.approx(3.0) and m["model_best"]["ade"] == pytest.approx(0.0, abs=1e-9)
    mm = m["multimodal"]["model"]
    assert mm["k"] == 2 and mm["count"] == 2
    assert mm["ade"] == pytest.approx(3.0) and mm["min_ade"] == pytest.approx(0.0, abs=1e-9)
    assert mm["miss_rate"] == 0.0 and mm["brier_min_fde"] == pytest.approx(0.36)
    assert mm["deviation_count"] == 1 and mm["deviation"]["5s"] == pytest.approx(0.0, abs=1e-9)
    cv = m["multimodal"]["constant velocity"]
    assert cv["k"] == 1 and cv["min_ade"] == pytest.approx(cv["ade"]) and cv["brier_min_fde"] == pytest.approx(cv["fde"])
    _, md = write_metrics(m, str(tmp_path))
    text = open(md).read()
    assert "Several futures" in text and "| model | 2 | 2 | 3.000 | 3.000 | 0.000 | 0.000 | 0.0 | 0.360 |" in text
    assert "| ADE / FDE @ 6 s (m), model best of its modes | 0.000 / 0.000 |" in text


def test_reverse_pair_counts_find_labels_that_are_not_converses():
    """``reverse_pair_counts``: pairs with an edge each way, once per cycle (elements and self-edges
    left out), and the ones whose published labels are converses; the metrics table reports it."""
    from tgn_ros.evaluation.replay_metrics import metrics_table, reverse_pair_counts, reverse_pairs
    from tgn_ros.predictions import Predictions

    def pred(src, dst, labels):
        probs = np.eye(3)[labels]  # no rule: the argmax labels are these
        return Predictions(0.0, "map", 0.5, ["a", "b", "c"], np.zeros((3, 12, 2)), np.zeros((3, 12, 2)),
                           src, dst, probs, [], np.zeros((0, 3)), [])

    ok = pred(["a", "b", "a", "c", "a", "light:1", "a"], ["b", "a", "c", "a", "a", "a", "light:1"], [1, 2, 0, 0, 1, 1, 2])
    bad = pred(["b", "c", "c", "b"], ["c", "b", "a", "a"], [1, 1, 2, 0])  # b-c both GOING; c -> a without a reverse
    assert reverse_pair_counts([ok]) == (2, 2)
    assert reverse_pair_counts([bad]) == (1, 0)
    assert reverse_pair_counts([ok, bad]) == (3, 2) and reverse_pairs((3, 2))["share"] == pytest.approx(2 / 3)
    assert reverse_pairs((0, 0))["share"] is None
    m = {"cycles": 1, "actor_samples": 0, "actors_with_full_future": 0, "horizon_s": 6.0, "ade": 1.0, "fde": 2.0,
         "collision_rate": 0.0, "reverse_pairs": reverse_pairs((3, 2)),
         "interactions": {"count": 0, "accuracy": None, "macro_f1": None, "per_class": {}},
         "hidden_lights": {"count": 0, "accuracy": None}}
    assert dict(metrics_table(m))["reverse-pair consistency (3 pairs with an edge each way)"] == "66.67 %"
