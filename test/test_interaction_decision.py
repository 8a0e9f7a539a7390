"""Calibrated interaction decisions: one decision per actor pair, fitted threshold, metadata."""
import io
import json
import math

import numpy as np
import pytest
import torch

from tgn_ros.interactions.interaction_decision import (META_KEY, PAIR_RULE, PATHS_RULE, InteractionDecision, decide,
                                                       decide_scored, fit_precision_gate, fit_threshold, labels_at,
                                                       pair_margins, prior_threshold)
from tgn_ros.predictions import Predictions

IGN, GO, YLD = 0, 1, 2
CONVERSE = {IGN: IGN, GO: YLD, YLD: GO}


def _random_graph(rng, a=9, drop=0.0):
    src, dst = np.nonzero(~np.eye(a, dtype=bool))
    keep = rng.random(len(src)) >= drop
    probs = rng.dirichlet([1.0, 1.0, 1.0], size=int(keep.sum()))
    return src[keep], dst[keep], probs


@pytest.mark.parametrize("threshold", [-2.0, 0.0, 0.5, 3.0])
def test_every_pair_gets_one_decision_reverse_labels_are_converse(threshold):
    rng = np.random.default_rng(3)
    src, dst, probs = _random_graph(rng)
    lab = decide(src, dst, probs, InteractionDecision(threshold))
    index = {(int(s), int(d)): e for e, (s, d) in enumerate(zip(src, dst))}
    for e, (s, d) in enumerate(zip(src, dst)):
        assert lab[index[(int(d), int(s))]] == CONVERSE[int(lab[e])]
    # a low threshold makes every pair interact, a high one none
    assert (lab > 0).all() if threshold == -2.0 else True
    assert (lab == 0).all() if threshold == 3.0 else True


def test_ties_and_string_ids_stay_consistent():
    """Identical probabilities on both edges (s_go == s_yld): still one direction per pair."""
    p = np.array([[0.1, 0.45, 0.45], [0.1, 0.45, 0.45]])
    for ids in (["b", "a"], ["a", "b"]):
        lab = decide([ids[0], ids[1]], [ids[1], ids[0]], p, InteractionDecision(0.0))
        assert sorted(lab.tolist()) == [GO, YLD]
        assert lab[ids.index("a")] == GO  # the endpoint first in sorted order goes


def test_pair_scores_use_both_edges():
    """i -> j says GOING weakly, j -> i says GOING strongly: j goes, i yields."""
    p = np.array([[0.2, 0.45, 0.35],   # 0 -> 1
                  [0.1, 0.85, 0.05]])  # 1 -> 0
    lab = decide([0, 1], [1, 0], p, InteractionDecision(0.0))
    assert lab.tolist() == [YLD, GO]
    m, d = pair_margins([0, 1], [1, 0], p)
    assert m[0] == m[1]
    s_go = 0.5 * (math.log(0.45) + math.log(0.05))
    s_yld = 0.5 * (math.log(0.35) + math.log(0.85))
    s_ign = 0.5 * (math.log(0.2) + math.log(0.1))
    assert m[0] == pytest.approx(np.logaddexp(s_go, s_yld) - s_ign)
    # a threshold above the margin: IGNORING both ways
    assert decide([0, 1], [1, 0], p, InteractionDecision(float(m[0]) + 1e-6)).tolist() == [IGN, IGN]


def test_single_edge_without_reverse_uses_its_own_probabilities():
    lab = decide([0], [1], np.array([[0.3, 0.1, 0.6]]), InteractionDecision(0.0))
    assert lab.tolist() == [YLD]
    assert decide([0], [1], np.array([[0.8, 0.1, 0.1]]), InteractionDecision(0.0)).tolist() == [IGN]


def test_element_edges_self_edges_and_nonfinite_are_ignoring():
    p = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [np.nan, 0.5, 0.5], [0.0, 1.0, 0.0]])
    lab = decide([0, 1, 2, 3], [1, 0, 3, 3], p, InteractionDecision(-5.0),
                 actor_edge=np.array([False, False, True, True]))
    assert lab.tolist() == [IGN, IGN, IGN, IGN]


def test_without_rule_argmax_and_predictions_use_the_rule():
    probs = np.array([[0.2, 0.5, 0.3], [0.2, 0.5, 0.3], [0.1, 0.1, 0.8], [0.1, 0.1, 0.8]])
    pred = Predictions(0.0, "map", 0.5, ["1", "2"], np.zeros((2, 12, 2)), np.zeros((2, 12, 2)),
                       ["1", "2", "element:7", "1"], ["2", "1", "1", "element:7"], probs, [], np.zeros((0, 3)), [])
    assert pred.edge_labels.tolist() == [GO, GO, YLD, YLD]  # argmax: inconsistent pair, element arrows
    pred.interaction_decision = InteractionDecision(0.0)
    lab = pred.edge_labels
    assert sorted(lab[:2].tolist()) == [GO, YLD] and lab[2:].tolist() == [IGN, IGN]
    empty = Predictions.empty(0.0)
    empty.interaction_decision = InteractionDecision(0.0)
    assert empty.edge_labels.shape == (0,)


def test_edge_labels_are_computed_once_and_again_for_new_inputs():
    probs = np.array([[0.2, 0.5, 0.3], [0.1, 0.1, 0.8]])
    pred = Predictions(0.0, "map", 0.5, ["1", "2"], np.zeros((2, 12, 2)), np.zeros((2, 12, 2)),
                       ["1", "2"], ["2", "1"], probs, [], np.zeros((0, 3)), [])
    first = pred.edge_labels
    assert pred.edge_labels is first and not first.flags.writeable
    pred.edge_probs = np.array([[0.9, 0.05, 0.05], [0.1, 0.8, 0.1]])  # a new array: labels again
    assert pred.edge_labels.tolist() == [IGN, GO]
    pred.edge_src, pred.edge_dst = ["2"], ["1"]
    pred.edge_probs = np.array([[0.1, 0.1, 0.8]])
    assert pred.edge_labels.tolist() == [YLD]


def test_fit_threshold_finds_the_best_cut():
    rng = np.random.default_rng(0)
    n = 400
    labels = rng.choice([IGN, GO, YLD], size=n, p=[0.8, 0.1, 0.1])
    margin = rng.normal(size=n) + 2.0 * (labels > 0)
    direction = np.where(rng.random(n) < 0.9, np.where(labels == YLD, YLD, GO), np.where(labels == YLD, GO, YLD))
    missed = np.array([3, 2, 1])
    thr, f1 = fit_threshold(margin, direction, labels, missed)

    def macro(t):
        pred = np.concatenate([labels_at(margin, direction, t), np.zeros(6, np.int64)])
        true = np.concatenate([labels, [0, 0, 0, 1, 1, 2]])
        out = []
        for c in (GO, YLD):
            tp = np.sum((pred == c) & (true == c))
            out.append(2 * tp / (np.sum(pred == c) + np.sum(true == c)))
        return float(np.mean(out))

    assert macro(thr) == pytest.approx(f1)
    grid = np.concatenate([np.sort(margin) - 1e-9, [margin.max() + 1]])
    assert f1 >= max(macro(t) for t in grid) - 1e-12
    assert 0.0 < thr < 2.5
    with pytest.raises(ValueError, match="no GOING"):
        fit_threshold(margin, direction, np.zeros(n, np.int64))


def test_prior_threshold_undoes_class_weights():
    assert prior_threshold([1.0, 1.0, 1.0]) == 0.0
    assert prior_threshold([0.1, 1.0, 1.0]) == pytest.approx(-math.log(0.1))
    with pytest.raises(ValueError):
        prior_threshold([0.0, 1.0, 1.0])


def test_meta_round_trip_and_validation():
    d = InteractionDecision(0.75, {"split": "val"})
    assert InteractionDecision.from_meta({META_KEY: d.to_meta()}) == d
    assert InteractionDecision.from_meta({}) is None and InteractionDecision.from_meta(None) is None
    for bad in ({"rule": "other", "version": 1, "threshold": 0.0}, {"rule": "pair_margin", "version": 1},
                {"rule": "pair_margin", "version": 1, "threshold": float("nan")},
                {"rule": "pair_margin", "version": 1, "threshold": "1"}, [1, 2]):
        with pytest.raises(ValueError):
            InteractionDecision.from_meta({META_KEY: bad})


def test_write_meta_keeps_weights_and_the_node_predictor_reads_the_rule(tmp_path):
    from node_helpers import make_map, make_model

    from tgn_ros.scene.map_format import load_map
    from tgn_ros.model.export import META_NAME, ModelLoadError, load_model, quiet_torchscript, write_meta
    from tgn_ros.predictor import Predictor

    src = make_model(tmp_path)
    dst = tmp_path / "calibrated.pt"
    write_meta(src, dst, {META_KEY: InteractionDecision(0.5, {"split": "val"}).to_meta()})
    a, b = load_model(src), load_model(dst)
    assert InteractionDecision.from_meta(a.meta) is None
    assert InteractionDecision.from_meta(b.meta).threshold == 0.5
    sa, sb = a.module.state_dict(), b.module.state_dict()
    assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)
    assert Predictor(b, load_map(make_map(tmp_path)), torch_threads=1).interaction_decision.threshold == 0.5
    with pytest.raises(ValueError, match="interaction_decision"):
        write_meta(src, tmp_path / "bad.pt", {META_KEY: {"rule": "pair_margin", "version": 1}})
    # a model file whose stored rule is malformed is refused at load time, naming the field
    meta = dict(a.meta)
    meta[META_KEY] = {"rule": "pair_margin", "version": 7, "threshold": 0.0}
    buf = io.BytesIO()
    with quiet_torchscript():
        torch.jit.save(a.module, buf, _extra_files={META_NAME: json.dumps(meta)})
    (tmp_path / "tampered.pt").write_bytes(buf.getvalue())
    with pytest.raises(ModelLoadError, match="interaction_decision"):
        load_model(tmp_path / "tampered.pt")


def test_predictions_labels_match_the_rule_on_the_string_ids():
    """``Predictions.edge_labels`` (integer endpoint codes) gives the labels of ``decide`` on the
    ids as strings, ties (the endpoint first in string order goes) and element edges included."""
    rng = np.random.default_rng(5)
    src, dst, probs = _random_graph(rng, a=12, drop=0.2)
    probs[::4] = [0.1, 0.45, 0.45]  # ties within an edge and across both edges of a pair
    names = [str(k) for k in (3, 10, 9, 100, 21, 2, 7, 11, 1, 0)] + ["element:4", "element:12"]
    s_ids, d_ids = [names[k] for k in src], [names[k] for k in dst]
    actor = np.array([not (a.startswith("element:") or b.startswith("element:")) for a, b in zip(s_ids, d_ids)])
    for threshold in (-3.0, 0.0, 0.7):
        rule = InteractionDecision(threshold)
        pred = Predictions(0.0, "map", 0.5, names[:10], np.zeros((10, 12, 2)), np.zeros((10, 12, 2)),
                           s_ids, d_ids, probs, [], np.zeros((0, 3)), [])
        pred.interaction_decision = rule
        want = decide(s_ids, d_ids, probs, rule, actor_edge=actor)
        assert pred.edge_labels.tolist() == want.tolist()
    assert (want[~actor] == IGN).all() and (decide(s_ids, d_ids, probs, InteractionDecision(-3.0), actor)[actor] > 0).all()


def test_fit_precision_gate_is_the_lowest_gate_precise_on_every_set():
    """Precision >= 0.5 for GOING and for YIELDING on every set; a class a set publishes nothing of
    is precise there; None when no gate that publishes anything reaches it."""
    go = np.full(4, GO)
    # set a: right at 4 and 2, wrong at 3 and 1 -> precise at >= 2 (2 of 3), not at >= 1 (2 of 4: 0.5, kept)
    a = (np.array([4.0, 3.0, 2.0, 1.0]), go, np.array([GO, IGN, GO, IGN]))
    assert fit_precision_gate([a]) == pytest.approx(0.0)  # 1 below the lowest: every candidate published
    assert fit_precision_gate([a], min_precision=0.6) == pytest.approx(1.5)  # >= 2: 2 of 3
    # set b: only its top candidate (3.5) is right -> b's 0.5 must stay out (>= 1: a 2 of 4, b 1 of 2)
    b = (np.array([3.5, 1.0, 0.5]), go[:3], np.array([GO, IGN, IGN]))
    assert fit_precision_gate([a, b]) == pytest.approx(0.75)
    # YIELDING counts on its own: c's wrong YIELDING at 4.5 must be gated out (>= 5: c's right GOING only)
    c = (np.array([5.0, 4.5]), np.array([GO, YLD]), np.array([GO, IGN]))
    assert fit_precision_gate([a, c]) == pytest.approx(4.75)
    # nothing precise enough: None (abstain); candidates IGNORING and -inf confidences do not count
    wrong = (np.array([2.0, 1.0, -np.inf]), np.array([GO, IGN, GO]), np.array([IGN, GO, GO]))
    assert fit_precision_gate([wrong]) is None and fit_precision_gate([]) is None
    with pytest.raises(ValueError, match="same length"):
        fit_precision_gate([(np.zeros(2), np.zeros(3, np.int64), np.zeros(2, np.int64))])


def test_gated_and_abstaining_rules_meta_versions_and_validation():
    """Version 2 stores the paths rule's gate and abstain; version 1 rules read ungated."""
    gated = InteractionDecision(rule=PATHS_RULE, min_confidence=-1.25, fitted={"sets": ["a", "b"]})
    off = InteractionDecision(0.5, rule=PAIR_RULE, abstain=True)
    for d in (gated, off):
        meta = d.to_meta()
        assert meta["version"] == 2 and InteractionDecision.from_meta({META_KEY: meta}) == d
    assert gated.gated and off.gated and not InteractionDecision(rule=PATHS_RULE).gated
    assert "pair margin >= -1.250" in gated.describe() and "abstain" in off.describe()
    old = {"rule": PATHS_RULE, "version": 1, "min_confidence": 3.0, "abstain": True, "fitted": {}}
    assert InteractionDecision.from_meta({META_KEY: old}) == InteractionDecision(rule=PATHS_RULE)
    for bad in ({"rule": PAIR_RULE, "version": 2, "threshold": 0.0, "min_confidence": 1.0},
                {"rule": PATHS_RULE, "version": 2, "min_confidence": float("inf")},
                {"rule": PATHS_RULE, "version": 2, "abstain": "yes"}):
        with pytest.raises(ValueError):
            InteractionDecision.from_meta({META_KEY: bad})


def test_decide_scored_confidence_candidates_and_abstention():
    """The confidence is the pair margin (equal on both edges, -inf off actor pairs); the pair rule's
    candidates are its labels; abstaining publishes IGNORING everywhere and counts the candidates."""
    rng = np.random.default_rng(8)
    src, dst, probs = _random_graph(rng, a=7)
    actor = (src != 6) & (dst != 6)  # node 6 is a traffic element
    rule = InteractionDecision(0.0)
    s = decide_scored(src, dst, probs, rule, actor)
    m, _ = pair_margins(src, dst, probs, actor)
    assert np.array_equal(s.confidence, m) and np.isneginf(s.confidence[~actor]).all()
    assert np.array_equal(s.labels, decide(src, dst, probs, rule, actor)) and np.array_equal(s.labels, s.candidates)
    n = int(np.sum(s.labels != IGN))
    assert n > 0 and s.counts() == (n, 0)
    off = decide_scored(src, dst, probs, InteractionDecision(0.0, abstain=True), actor)
    assert (off.labels == IGN).all() and np.array_equal(off.candidates, s.labels) and off.counts() == (0, n)
    assert (decide(src, dst, probs, InteractionDecision(0.0, abstain=True), actor) == IGN).all()
    with pytest.raises(ValueError, match="endpoints"):
        decide_scored(None, None, probs, rule)


def test_precision_gate_with_confidence_needs_more_than_lucky_labels():
    """fit_precision_gate with z > 0 judges a set's precision by its Wilson lower bound: 2 right of
    the top 3 pass the point estimate, not 95 % confidence; 45 of the top 60 pass both."""
    from tgn_ros.interactions.interaction_decision import fit_precision_gate, wilson_lower_bound

    assert wilson_lower_bound(np.array([0, 5, 50]), np.array([0, 10, 100]), 1.96) == pytest.approx(
        [1.0, 0.2366, 0.4038], abs=1e-4)
    conf = np.linspace(10.0, 0.0, 100)
    cand = np.ones(100, np.int64)
    few = np.zeros(100, np.int64)
    few[[0, 2]] = 1  # 2 of the top 3
    assert fit_precision_gate([(conf, cand, few)], 0.5) is not None
    assert fit_precision_gate([(conf, cand, few)], 0.5, z=1.96) is None
    many = np.zeros(100, np.int64)
    many[:60] = np.where(np.arange(60) % 4 == 3, 0, 1)  # 45 of the top 60 right, none below
    gate = fit_precision_gate([(conf, cand, many)], 0.5, z=1.96)
    kept = conf > gate
    assert gate is not None and kept.sum() >= 60 and wilson_lower_bound(many[kept].sum(), kept.sum(), 1.96) >= 0.5
