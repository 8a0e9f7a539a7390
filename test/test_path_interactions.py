"""The predicted_paths interaction rule: the autolabeler v2 on the predicted paths."""
import math

import numpy as np
import pytest

from tgn_ros.interactions.interaction_decision import META_KEY, PATHS_RULE, InteractionDecision, decide
from tgn_ros.interactions.path_interactions import PathInputs, path_interactions
from tgn_ros.predictions import Predictions, drop_non_finite

IGN, GO, YLD = 0, 1, 2
DT = 0.5
T = 12
PATHS = InteractionDecision(rule=PATHS_RULE)


def straight(p0, heading, speeds):
    """(T, 2) predicted positions at (k + 1) * DT from p0 along ``heading``, per-step speeds (T,)."""
    s = np.cumsum(np.asarray(speeds, float) * DT)
    return np.asarray(p0, float) + s[:, None] * np.array([math.cos(heading), math.sin(heading)])


def crossing(b_speed=8.0, b_start=-22.0, c_speeds=None):
    """Actor a drives east through the origin at 10 m/s from x = -20; b drives north through it from
    y = ``b_start``; c (optional) stands 30 m away or follows ``c_speeds`` northwards from (0, -14)."""
    cur = [[-20.0, 0.0, 0.0], [0.0, b_start, math.pi / 2]]
    pos = [straight(cur[0][:2], 0.0, np.full(T, 10.0)), straight(cur[1][:2], math.pi / 2, np.full(T, b_speed))]
    if c_speeds is not None:
        cur.append([0.0, -14.0, math.pi / 2])
        pos.append(straight(cur[2][:2], math.pi / 2, c_speeds))
    return np.array(cur), np.stack(pos)


def test_crossing_paths_first_arrival_goes_reverse_is_converse_elements_ignoring():
    cur, pos = crossing()  # a at the origin after 2.0 s, b after 2.75 s: gap 0.75 s
    src, dst = np.array([0, 1, 0, -1]), np.array([1, 0, -1, 1])
    lab = path_interactions(PathInputs(src, dst, cur, pos, None, DT))
    assert lab.tolist() == [GO, YLD, IGN, IGN]


def test_long_gaps_are_ignoring_and_the_predicted_wait_is_yielding():
    cur, pos = crossing(b_speed=4.0)  # b at the origin after 5.5 s: gap 3.5 s, no interaction
    assert path_interactions(PathInputs(np.array([0, 1]), np.array([1, 0]), cur, pos, None, DT)).tolist() == [IGN, IGN]
    # c is predicted to brake to a stop 8 m short of a's path and to wait there while a passes
    c_speeds = np.concatenate([[6.0, 4.0, 2.0, 0.0], np.zeros(T - 4)])
    cur, pos = crossing(b_speed=4.0, b_start=-60.0, c_speeds=c_speeds)
    lab = path_interactions(PathInputs(np.array([0, 2]), np.array([2, 0]), cur, pos, None, DT))
    assert lab.tolist() == [GO, YLD]


def test_sizes_non_finite_inputs_and_shapes():
    cur, pos = crossing()
    src, dst = np.array([0, 1]), np.array([1, 0])
    wide = path_interactions(PathInputs(src, dst, cur, pos, np.array([[4.5, 1.8], [np.nan, -1.0]]), DT))
    assert wide.tolist() == [GO, YLD]  # unusable sizes take the default
    bad = pos.copy()
    bad[1, 3:] = np.nan
    lab = path_interactions(PathInputs(src, dst, cur, bad, None, DT))
    assert lab.dtype == np.int64 and set(lab.tolist()) <= {IGN, GO, YLD}
    assert path_interactions(PathInputs(np.zeros(0, np.int64), np.zeros(0, np.int64), cur, pos, None, DT)).shape == (0,)
    with pytest.raises(ValueError, match="positions"):
        path_interactions(PathInputs(src, dst, cur, pos[:1], None, DT))


def test_rule_metadata_and_decide_needs_the_paths():
    meta = PATHS.to_meta()
    assert meta["rule"] == PATHS_RULE and "threshold" not in meta
    assert InteractionDecision.from_meta({META_KEY: meta}) == PATHS and PATHS.needs_paths
    assert not InteractionDecision(0.5).needs_paths
    with pytest.raises(ValueError, match="rule"):
        InteractionDecision(rule="nearest")
    probs = np.full((2, 3), 1.0 / 3.0)
    with pytest.raises(ValueError, match="predicted paths"):
        decide(np.array([0, 1]), np.array([1, 0]), probs, PATHS)


def test_predictions_publish_what_their_paths_imply():
    """Predictions.edge_labels with the rule: the labels of its own paths (ids -> rows, element
    edges IGNORING), recomputed for new paths, refused without current poses; drop_non_finite
    keeps the sizes aligned."""
    cur, pos = crossing()
    probs = np.tile([0.9, 0.05, 0.05], (4, 1))  # the head says IGNORING everywhere: not read
    pred = Predictions(0.0, "map", DT, ["a", "b"], pos, np.zeros_like(pos), ["a", "b", "a", "element:3"],
                       ["b", "a", "element:3", "b"], probs, [], np.zeros((0, 3)), [], current_poses=cur,
                       actor_sizes=np.tile([4.5, 1.8], (2, 1)), interaction_decision=PATHS)
    assert pred.edge_labels.tolist() == [GO, YLD, IGN, IGN]
    pred.positions = crossing(b_speed=4.0)[1]  # b 3.5 s behind a at the crossing
    assert pred.edge_labels.tolist() == [IGN] * 4
    pred.current_poses = None
    with pytest.raises(ValueError, match="current_poses"):
        pred.edge_labels
    pred.current_poses = cur
    pred.positions = pos.copy()
    pred.positions[0, 4] = np.nan
    kept, drops = drop_non_finite(pred)
    assert kept.actor_ids == ["b"] and kept.actor_sizes.shape == (1, 2) and drops["output.non_finite_actor"] == 1
    assert kept.edge_src == ["element:3"] and kept.edge_labels.tolist() == [IGN]


def test_gated_rule_publishes_confident_pairs_counts_the_rest_and_diagnostics_report_them():
    """A min_confidence gate on the pair margin: above it the paths' labels, below it IGNORING
    (abstained, counted); the confidence is the same on both edges of the pair, -inf on element
    edges; an abstaining rule publishes nothing; /diagnostics counts both per cycle."""
    from tgn_ros.interactions.interaction_decision import pair_margins
    from tgn_ros.ros.cycle_report import CycleResult, cycle_values

    cur, pos = crossing()
    src_ids, dst_ids = ["a", "b", "a", "element:3"], ["b", "a", "element:3", "b"]
    probs = np.array([[0.2, 0.5, 0.3], [0.3, 0.3, 0.4], [0.9, 0.05, 0.05], [0.1, 0.8, 0.1]])
    margin = float(pair_margins([0, 1], [1, 0], probs[:2])[0][0])

    def scores(rule):
        pred = Predictions(0.0, "map", DT, ["a", "b"], pos, np.zeros_like(pos), src_ids, dst_ids, probs, [],
                           np.zeros((0, 3)), [], current_poses=cur, actor_sizes=None, interaction_decision=rule)
        return pred, pred.edge_scores

    for gate, want, counts in ((margin - 0.01, [GO, YLD, IGN, IGN], (2, 0)), (margin + 0.01, [IGN] * 4, (0, 2))):
        pred, s = scores(InteractionDecision(rule=PATHS_RULE, min_confidence=gate))
        assert s.labels.tolist() == want and pred.edge_labels.tolist() == want
        assert s.candidates.tolist() == [GO, YLD, IGN, IGN] and s.counts() == counts
        assert s.confidence[0] == s.confidence[1] == pytest.approx(margin) and np.isneginf(s.confidence[2:]).all()
        values = cycle_values(CycleResult(stamp=1.0, stamp_ns=10 ** 9, predictions=pred), {}, {}, {}, 0.5)
        assert (values["interactions.published"], values["interactions.abstained"]) == counts
    _, s = scores(InteractionDecision(rule=PATHS_RULE, abstain=True))
    assert s.labels.tolist() == [IGN] * 4 and s.counts() == (0, 2)
    _, s = scores(PATHS)  # ungated: every label of the paths
    assert s.labels.tolist() == [GO, YLD, IGN, IGN] and s.counts() == (2, 0)
    with pytest.raises(ValueError, match="min_confidence"):
        InteractionDecision(0.0, min_confidence=1.0)  # the pair rule's gate is its threshold


def test_modes_weigh_every_pair_of_modes_by_their_probabilities():
    """mode_interactions: a's likely mode (0.7) passes before b, its other mode (0.3) arrives after
    b: p_going 0.7 / p_yielding 0.3 on a -> b, swapped on b -> a; modes of probability 0 and
    element edges count for nothing; one mode per actor gives the predicted-paths labels."""
    from tgn_ros.interactions.path_interactions import mode_interactions

    cur, pos = crossing()  # a at the origin after 2.0 s, b after 2.75 s
    slow = straight(cur[0][:2], 0.0, np.full(T, 6.0))  # a after 3.33 s: b goes first (gap 0.58 s)
    modes = np.full((2, 3, T, 2), np.nan)
    modes[0, 0], modes[0, 1], modes[1, 0] = pos[0], slow, pos[1]
    probs = np.array([[0.7, 0.3, 0.0], [1.0, 0.0, 0.0]])
    src, dst = np.array([0, 1, 0]), np.array([1, 0, -1])
    inputs = PathInputs(src, dst, cur, pos, None, DT, modes, probs)
    p_go, p_yld = mode_interactions(inputs)
    assert p_go == pytest.approx([0.7, 0.3, 0.0]) and p_yld == pytest.approx([0.3, 0.7, 0.0])
    one_go, one_yld = mode_interactions(inputs._replace(mode_positions=None, mode_probs=None))
    assert one_go.tolist() == [1.0, 0.0, 0.0] and one_yld.tolist() == [0.0, 1.0, 0.0]
    assert path_interactions(inputs).tolist() == [GO, YLD, IGN]
    with pytest.raises(ValueError, match="modes"):
        mode_interactions(inputs._replace(mode_positions=modes[:1], mode_probs=probs[:1]))


def test_modes_rule_labels_the_likelier_order_with_the_modes_log_odds_in_its_confidence():
    """The predicted_modes rule: the direction with the larger mode probability, its confidence the
    pair margin plus logit(that probability) on both edges of the pair, a gate on it; a
    single-path Predictions (no modes) labels as predicted_paths; the rule round-trips through
    the metadata."""
    from tgn_ros.interactions.interaction_decision import MODES_RULE, pair_margins

    cur, pos = crossing()
    slow = straight(cur[0][:2], 0.0, np.full(T, 6.0))
    probs = np.array([[0.2, 0.5, 0.3], [0.3, 0.3, 0.4], [0.9, 0.05, 0.05]])
    margin = float(pair_margins([0, 1], [1, 0], probs[:2])[0][0])
    mode_pos = np.stack([np.stack([pos[0], slow]), np.stack([pos[1], pos[1]])])  # (2, 2, T, 2)

    def scores(rule, a_probs=(0.3, 0.7)):
        pred = Predictions(0.0, "map", DT, ["a", "b"], pos, np.zeros_like(pos), ["a", "b", "a"],
                           ["b", "a", "element:3"], probs, [], np.zeros((0, 3)), [], current_poses=cur,
                           actor_sizes=None, interaction_decision=rule, mode_positions=mode_pos,
                           mode_probs=np.array([a_probs, (1.0, 0.0)]))
        return pred.edge_scores

    rule = InteractionDecision(rule=MODES_RULE)
    assert rule.needs_paths and rule.needs_modes and not PATHS.needs_modes
    assert InteractionDecision.from_meta({META_KEY: rule.to_meta()}) == rule
    s = scores(rule)  # a's likelier mode (0.7, listed second here) arrives after b: a yields
    assert s.labels.tolist() == [YLD, GO, IGN]
    want = margin + math.log(0.7 / 0.3)
    assert s.confidence[0] == pytest.approx(want) and s.confidence[1] == pytest.approx(want)
    assert np.isneginf(s.confidence[2])
    assert scores(rule, (0.8, 0.2)).labels.tolist() == [GO, YLD, IGN]
    gated = scores(InteractionDecision(rule=MODES_RULE, min_confidence=want + 0.01))
    assert gated.labels.tolist() == [IGN] * 3 and gated.candidates.tolist() == [YLD, GO, IGN]
    assert gated.counts() == (0, 2)
    single = Predictions(0.0, "map", DT, ["a", "b"], pos, np.zeros_like(pos), ["a", "b"], ["b", "a"], probs[:2], [],
                         np.zeros((0, 3)), [], current_poses=cur, interaction_decision=rule)
    assert single.edge_labels.tolist() == [GO, YLD]
    assert InteractionDecision(rule=MODES_RULE, min_confidence=1.0).describe().endswith("confidence >= 1.000)")


def test_element_pairs_publish_only_pairs_that_a_traffic_element_regulates():
    """element_pairs: a label is published only where both vehicles have an element neighbour
    (the others abstain, counted); stored as version 3, read back; a version 2 reader's rule keeps
    every pair; the mask itself on codes."""
    from tgn_ros.interactions.interaction_decision import element_pair_mask

    # codes: 0 a, 1 b, 2 c (actors), 3 an element; a and b have an edge to / from it, c has none
    src, dst, is_el = np.array([0, 1, 0, 3, 1, 2]), np.array([1, 0, 2, 0, 3, 0]), np.array([0, 0, 0, 1], bool)
    assert element_pair_mask(src, dst, is_el).tolist() == [True, True, False, False, False, False]
    cur, pos = crossing(c_speeds=np.full(T, 8.0))  # c drives north ahead of b: it crosses a's path too
    probs = np.tile([0.2, 0.5, 0.3], (6, 1))
    ids = (["a", "b", "a", "c", "element:3", "b"], ["b", "a", "c", "a", "a", "element:3"])

    def scores(rule):
        return Predictions(0.0, "map", DT, ["a", "b", "c"], pos, np.zeros_like(pos), *ids, probs, [],
                           np.zeros((0, 3)), [], current_poses=cur, interaction_decision=rule).edge_scores

    free = scores(PATHS)
    assert free.labels[:4].tolist() == [GO, YLD, YLD, GO]  # c reaches the crossing before a
    rule = InteractionDecision(rule=PATHS_RULE, element_pairs=True)
    s = scores(rule)
    assert s.labels.tolist() == [GO, YLD, IGN, IGN, IGN, IGN] and s.counts() == (2, 0)  # a-c: not a candidate
    meta = rule.to_meta()
    assert meta["version"] == 3 and meta["element_pairs"] is True
    assert InteractionDecision.from_meta({META_KEY: meta}) == rule and rule.gated
    assert "traffic element" in rule.describe()
    assert "element_pairs" not in PATHS.to_meta() and PATHS.to_meta()["version"] == 2
    with pytest.raises(ValueError, match="element_pair"):
        decide(np.array([0, 1]), np.array([1, 0]), probs[:2], InteractionDecision(0.0, element_pairs=True))
