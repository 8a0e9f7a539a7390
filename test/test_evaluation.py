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
    n = doc["scored_samples"]
    assert f"| all | all speeds | shipped | {n} |" in table                  # the band table, CV beside
    bands = doc["speed_bands"]["all"]
    assert sum(b["shipped"]["n"] for k, b in bands.items() if k != "all speeds") == n
    assert bands["all speeds"]["constant velocity"]["ade"] == pytest.approx(doc["metrics"]["all"]["constant velocity"]["ade"])
