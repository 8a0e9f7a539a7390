"""Speed bands and along- / cross-track error: hand-computed values in the metric, the band split,
the table and tgn evaluate's accumulator (real-eval's and the replay metrics' bands:
test_evaluation.py)."""
import math

import numpy as np
import pytest

from tgn_ros.evaluation.batch_metrics import Accumulator
from tgn_ros.evaluation.speed_bands import (ALL_SPEEDS, BAND_LABELS, band_metrics, band_table, error_summary,
                                            sample_errors, speed_band)
from tgn_ros.jobs.evaluate import band_rows
from tgn_ros.metrics import along_cross_errors
from tgn_ros.scene.graph_batch import GraphBatch

DT = 0.5
T = 12


def _straight(speed, heading=0.0, n=1):
    """(n, T, 2) positions at speed (m/s) along ``heading`` from the origin, steps of DT."""
    s = speed * DT * np.arange(1, T + 1)
    return np.tile(np.stack([s * math.cos(heading), s * math.sin(heading)], axis=-1), (n, 1, 1))


def test_lateral_offset_is_cross_track_and_a_short_path_is_negative_along_track():
    gt = _straight(10.0, heading=math.radians(30), n=3)
    left = np.array([-math.sin(math.radians(30)), math.cos(math.radians(30))])
    ahead = np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])
    pred = gt.copy()
    pred[0] += 1.5 * left          # 1.5 m to the left of the true path at every step
    pred[1] -= 4.0 * ahead         # 4 m short
    pred[2] += 2.0 * ahead - 0.5 * left   # 2 m beyond, 0.5 m to the right
    along, cross = along_cross_errors(pred, gt, np.zeros(3))
    np.testing.assert_allclose(along[:, -1], [0.0, -4.0, 2.0], atol=1e-9)
    np.testing.assert_allclose(cross[:, -1], [1.5, 0.0, -0.5], atol=1e-9)
    np.testing.assert_allclose(cross[0], 1.5, atol=1e-9)  # every step, not only the last
    # the direction is the true path's at the last step: a path that turns to +y ends heading +y
    turn = np.zeros((1, T, 2))
    turn[0, :6, 0] = np.arange(1, 7)
    turn[0, 6:, 0] = 6.0
    turn[0, 6:, 1] = np.arange(1, 7)
    a, c = along_cross_errors(turn + np.array([1.0, 0.0]), turn, np.zeros(1))
    assert a[0, -1] == pytest.approx(0.0) and c[0, -1] == pytest.approx(-1.0)   # +x is to the right of +y
    # a standing vehicle: the direction is its current yaw
    still = np.zeros((1, T, 2))
    a, c = along_cross_errors(still + np.array([0.0, 2.0]), still, np.array([math.pi / 2]))
    assert a[0, -1] == pytest.approx(2.0) and c[0, -1] == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError):
        along_cross_errors(np.zeros((1, T, 2)), np.zeros((1, T - 1, 2)))


def test_band_edges_include_the_lower_edge():
    v = np.array([0.0, 0.999, 1.0, 2.99, 3.0, 5.99, 6.0, 9.99, 10.0, 14.99, 15.0, 40.0, np.nan, -0.1])
    assert speed_band(v).tolist() == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, -1, -1]
    assert BAND_LABELS == ("0-1", "1-3", "3-6", "6-10", "10-15", ">= 15")


def test_band_metrics_and_table_hand_computed():
    gt = np.concatenate([_straight(12.0), _straight(12.0), _straight(0.5)])
    pred = gt.copy()
    pred[0, :, 1] += 2.0    # 12 m/s, 2 m to the left
    pred[1, :, 1] -= 4.0    # 12 m/s, 4 m to the right
    pred[2, :, 0] -= 3.0    # 0.5 m/s, 3 m short
    speed = np.array([12.0, 12.0, 0.5])
    m = band_metrics({"model": sample_errors(pred, gt, np.zeros(3)), "constant velocity": sample_errors(gt, gt)},
                     speed)
    assert list(m) == [ALL_SPEEDS, *BAND_LABELS]
    fast = m["10-15"]["model"]
    assert fast["n"] == 2 and fast["ade"] == pytest.approx(3.0) and fast["fde"] == pytest.approx(3.0)
    assert fast["cross"] == pytest.approx(-1.0) and fast["cross_abs"] == pytest.approx(3.0)
    assert fast["along"] == pytest.approx(0.0) and len(fast["error_by_step"]) == T
    slow = m["0-1"]["model"]
    assert slow["along"] == pytest.approx(-3.0) and slow["along_abs"] == pytest.approx(3.0)
    assert m[ALL_SPEEDS]["model"]["n"] == 3 and m["3-6"]["model"]["n"] == 0
    assert math.isnan(m["3-6"]["model"]["ade"]) and error_summary(np.zeros((0, T)), [], [])["n"] == 0
    lines = band_table({"moving": m}, "speed at t (m/s)")
    assert "speed at t (m/s)" in lines[0] and "CV ADE / FDE" in lines[0]
    assert "| moving | 10-15 | model | 2 | 3.000 / 3.000 | 0.000 / 0.000 |  |  | 0.00 / 0.00 | 0.00 / 0.00 " \
           "| -1.00 / 3.00 | 0.00 / 0.00 |" in lines
    assert not any("| 3-6 |" in line for line in lines)           # empty bands are left out
    # against a reference with errors the change is printed
    m2 = band_metrics({"model": sample_errors(pred, gt, np.zeros(3)),
                       "constant velocity": sample_errors(gt + np.array([0.0, 6.0]), gt, np.zeros(3))}, speed)
    row = [line for line in band_table({"all": m2}, "v") if line.startswith("| all | 10-15 |")][0]
    assert "| -50.0 % | -50.0 % |" in row and "| 6.00 / 6.00 |" in row


def test_evaluate_accumulator_bands_by_input_speed():
    """Two actors in their node frames (heading +x): one at 12 m/s predicted 2 m to the left, one
    at 2 m/s predicted 1 m short."""
    poses = np.array([[10.0, 0.0, math.pi / 2], [0.0, 0.0, 0.0]])
    past = np.zeros((2, 5, 6), np.float32)
    past[:, :, 4:] = 1.0
    past[0, -1, 2], past[1, -1, 2] = 12.0, 2.0
    fut = np.zeros((2, T, 4), np.float32)
    fut[0, :, 0] = 12.0 * DT * np.arange(1, T + 1)
    fut[1, :, 0] = 2.0 * DT * np.arange(1, T + 1)
    traj = fut.copy()
    traj[0, :, 1] += 2.0
    traj[1, :, 0] -= 1.0
    b = GraphBatch(node_types=np.eye(7, dtype=np.float32)[[0, 0]], node_poses=poses, past_states=past,
                   rasters=np.zeros((2, 7, 4, 4), np.uint8), edge_index=np.zeros((2, 0), np.int64),
                   node_scene=np.zeros(2, np.int64), is_actor=np.ones(2, bool), node_ids=["a", "b"],
                   element_ids=np.full(2, -1), scene_stamps=np.zeros(1), scene_sizes=np.array([2]),
                   actor_sizes=np.array([[4.5, 1.8]] * 2, np.float32), future=fut, future_mask=np.ones((2, T), bool),
                   edge_labels=np.zeros(0, np.int64), light_labels=np.full(2, -1), light_hidden=np.zeros(2, bool))
    acc = Accumulator(T)
    acc.add(b, {"traj": traj, "edge_probs": np.zeros((0, 3), np.float32), "light_logits": np.zeros((2, 3), np.float32)},
            False, False)
    r = acc.result()["all"]
    assert r["bands"]["10-15"]["n"] == 1 and r["bands"]["10-15"]["cross"] == pytest.approx(2.0, abs=1e-4)
    assert r["bands"]["1-3"]["along"] == pytest.approx(-1.0, abs=1e-4)
    assert r["along"] == pytest.approx(-0.5, abs=1e-4) and r["cross_abs"] == pytest.approx(1.0, abs=1e-4)
    lines = band_rows({"tgn": {"all": r, "target": acc.result()["target"]}})
    assert any(line.startswith("| all | 10-15 | tgn | 1 | 2.000 / 2.000 |") for line in lines)


def test_paths_ending_off_every_vehicle_lane_are_counted_by_band():
    """On the built-in map (an east-west road, lanes at y = +-1.75 m): a path ending between the two
    lanes is on the road, 3.25 m beside the outer lane and far from any road is off it."""
    from tgn_ros.evaluation.lane_departure import OFF_LANE_DISTANCE, TRUE_PATH, end_lane_distances, off_lane
    from tgn_ros.evaluation.samples import SampleSet
    from tgn_ros.evaluation.subsets import subset_band_metrics
    from tgn_ros.scene.builtin_scene import builtin_map
    from tgn_ros.scene.lane_index import VehicleLaneIndex

    gt = np.tile(np.linspace([20.0, -1.75], [80.0, -1.75], T), (3, 1, 1))   # 10 m/s on the eastbound lane
    pred = gt.copy()
    pred[0, -1] = [80.0, 0.0]      # between the lanes: 1.75 m from both
    pred[1, -1] = [80.0, 5.0]      # 3.25 m beside the westbound lane
    pred[2, -1] = [-30.0, 60.0]    # no road near
    s = SampleSet(np.zeros(3, np.int64), ["a", "b", "c"], np.ones(3, bool), gt, {"m": pred, "constant velocity": gt},
                  np.tile([4.5, 1.8], (3, 1)), np.zeros(3), np.full(3, 10.0), np.zeros(3), np.full(3, 60.0),
                  np.full(3, np.inf), ["r"] * 3, 1)
    d = end_lane_distances(s, {"r": VehicleLaneIndex(builtin_map())})
    np.testing.assert_allclose(d["m"][:2], [1.75, 3.25], atol=1e-9)
    assert np.isinf(d["m"][2]) and np.allclose(d[TRUE_PATH], 0.0, atol=1e-9) and OFF_LANE_DISTANCE == 2.0
    assert off_lane(d)["m"].tolist() == [False, True, True]
    assert np.isnan(end_lane_distances(s, {})["m"]).all()         # no map for the recording: unknown
    b = subset_band_metrics(s, d)["moving"]["10-15"]
    assert b["m"]["off_lane"] == pytest.approx(2 / 3) and b["m"]["off_lane_true"] == 0.0
    assert b["constant velocity"]["off_lane"] == 0.0
    lines = band_table({"moving": {"10-15": b}}, "speed at t (m/s)")
    assert lines[0].endswith("ends off lane at 6 s, % (CV, true path) |") and lines[2].endswith("| 66.7 (0.0, 0.0) |")
    assert "off lane" not in band_table({"moving": {"10-15": {"m": error_summary(*sample_errors(pred, gt))}}}, "v")[0]
