"""tgn_ros.interactions.label_display: a published label's confidence in ``~/output/interactions``
(object and CDR encoders) and as its arrow's opacity in the RViz markers and the Foxglove scene."""
import math

import numpy as np
import pytest
from foxglove.messages import SceneUpdate
from rclpy.serialization import deserialize_message, serialize_message

from msg_adapters import cdr
from msg_adapters.node_types import DiagnosticArray, MarkerArray
from msg_adapters.output_readers import diagnostic_numbers_finite
from msg_adapters.outputs import encode_interactions, encode_markers
from node_helpers import small_predictions
from test_foxglove_scene import Decoded, _schema_fields
from tgn_ros.interactions.interaction_decision import InteractionDecision
from tgn_ros.interactions.label_display import (ARROW_ALPHA_FLOOR, CONFIDENCE_KEY, arrow_alpha,
                                                published_confidences)
from tgn_ros.predictions import Predictions
from tgn_ros.replay.foxglove_scene import scene_update
from tgn_ros.types import INTERACTION_NAMES

# pair margins of the scene below (pair rule, both edges of a pair agree):
CONF_AB = math.log(0.95 / 0.05)  # a GOING b: 2.944
CONF_CD = math.log(0.7 / 0.3)    # c GOING d: 0.847
ACTORS = {"a": (0.0, 0.0), "b": (10.0, 0.0), "c": (0.0, 10.0), "d": (10.0, 10.0)}


def roundtrip(msg):
    return deserialize_message(serialize_message(msg), type(msg))


def scene(decision=None) -> Predictions:
    """Four actors: a -> b interacts with high confidence, c -> d with low, a -> c not (pair margin
    log(0.2 / 0.8) < 0), and an element edge; the pair rule at threshold 0 unless ``decision``."""
    T = 4
    ids = list(ACTORS)
    pos = np.array([[ACTORS[i]] * T for i in ids], np.float64)
    src = ["a", "b", "c", "d", "a", "c", "element:7"]
    dst = ["b", "a", "d", "c", "c", "a", "a"]
    probs = np.array([[0.05, 0.9, 0.05], [0.05, 0.05, 0.9], [0.3, 0.5, 0.2], [0.3, 0.2, 0.5],
                      [0.8, 0.1, 0.1], [0.8, 0.1, 0.1], [0.1, 0.8, 0.1]])
    return Predictions(3.0, "map", 0.5, ids, pos, np.zeros_like(pos), src, dst, probs, [7],
                       np.array([[0.1, 0.2, 0.7]]), [0],
                       interaction_decision=decision or InteractionDecision(0.0))


def statuses(msg):
    return {s.name: (s.message, [(kv.key, kv.value) for kv in s.values]) for s in msg.status}


def arrows(msg):
    """edge "src->dst" -> alpha of its arrow in a MarkerArray."""
    return {m.text.split()[0]: m.color.a for m in msg.markers if m.ns == "tgn/interactions"}


def foxglove_edges(pred):
    """edge "src->dst" -> (alpha of its arrow, metadata) in the Foxglove scene."""
    schema = _schema_fields(SceneUpdate.get_schema().data)
    up = Decoded(schema, "SceneUpdate", scene_update(pred, {7: (5.0, 5.0)}, {}).encode())
    out = {}
    for e in up.get("entities"):
        eid = e.one("id", "")
        if eid.startswith("edge/"):
            (arrow,) = e.get("arrows")
            meta = {m.get("key")[0].decode(): m.get("value")[0].decode() for m in e.get("metadata")}
            out[eid[len("edge/"):]] = (arrow.get("color")[0].one("a"), meta)
    return out


def label_of(pred, edge):
    """The published label name of edge "src->dst"."""
    e = [f"{s}->{d}" for s, d in zip(pred.edge_src, pred.edge_dst)].index(edge)
    return INTERACTION_NAMES[int(pred.edge_labels[e])]


def test_arrow_alpha_rises_with_confidence_above_the_floor_and_stays_finite():
    c = np.array([-np.inf, np.nan, -1e308, -50.0, 0.0, CONF_CD, CONF_AB, 50.0, 1e308, np.inf])
    a = arrow_alpha(c)
    assert a.shape == (10,) and np.all(np.isfinite(a))
    assert a[0] == a[1] == ARROW_ALPHA_FLOOR  # no confidence (argmax labels, NaN): the floor
    assert a[4] == pytest.approx(ARROW_ALPHA_FLOOR + 0.5 * (1 - ARROW_ALPHA_FLOOR))  # sigmoid(0) = 1/2
    assert a[5] == pytest.approx(ARROW_ALPHA_FLOOR + (1 - ARROW_ALPHA_FLOOR) * 0.7)  # p(interacts) = 0.7
    assert np.all(np.diff(a[3:8]) > 0) and np.all(np.diff(a[2:]) >= 0)
    assert ARROW_ALPHA_FLOOR <= a.min() and a.max() == 1.0


def test_diagnostics_carry_the_confidence_of_every_published_label():
    pred = scene()
    scored = pred.edge_scores
    assert [INTERACTION_NAMES[k] for k in scored.labels] == ["GOING", "YIELDING", "GOING", "YIELDING",
                                                             "IGNORING", "IGNORING", "IGNORING"]
    data = cdr.serialize_interactions(pred)
    msg = roundtrip(encode_interactions(pred))
    assert deserialize_message(data, DiagnosticArray) == msg and diagnostic_numbers_finite(data)
    st = statuses(msg)
    for e, (src, dst) in enumerate(zip(pred.edge_src, pred.edge_dst)):
        label, values = st[f"{src}->{dst}"]
        assert [k for k, _ in values[:3]] == list(INTERACTION_NAMES)  # the probabilities stay first
        if label == "IGNORING":
            assert len(values) == 3  # no confidence on an edge that is not published
            continue
        assert values[3][0] == CONFIDENCE_KEY and len(values) == 4
        value = float(values[3][1])
        assert math.isfinite(value) and value == pytest.approx(float(scored.confidence[e]), abs=5e-5)
    assert float(dict(st["a->b"][1])[CONFIDENCE_KEY]) == pytest.approx(CONF_AB, abs=5e-5)
    assert float(dict(st["d->c"][1])[CONFIDENCE_KEY]) == pytest.approx(CONF_CD, abs=5e-5)
    assert published_confidences(scored) == {0: "2.9444", 1: "2.9444", 2: "0.8473", 3: "0.8473"}


def test_labels_without_a_confidence_publish_no_number():
    """Without a calibrated rule the argmax labels have confidence -inf: no key, arrows at the floor."""
    pred = small_predictions()
    assert pred.interaction_decision is None and not np.isfinite(pred.edge_scores.confidence).any()
    msg = roundtrip(encode_interactions(pred))
    assert deserialize_message(cdr.serialize_interactions(pred), DiagnosticArray) == msg
    assert [s.message for s in msg.status] == ["GOING", "YIELDING", "IGNORING"]
    assert all(CONFIDENCE_KEY not in {kv.key for kv in s.values} for s in msg.status)
    alphas = arrows(roundtrip(encode_markers(pred, actor_positions={"a": (0.0, 0.0)})))
    assert alphas == {"a->b": ARROW_ALPHA_FLOOR, "b->a": ARROW_ALPHA_FLOOR}
    assert {k: a for k, (a, _) in foxglove_edges(pred).items()} == pytest.approx(alphas)
    assert all(CONFIDENCE_KEY not in meta for _, meta in foxglove_edges(pred).values())


def test_marker_and_foxglove_alpha_follow_the_confidence():
    pred = scene()
    msg = roundtrip(encode_markers(pred, element_positions={7: (5.0, 5.0)}, actor_positions=ACTORS))
    ours = deserialize_message(cdr.serialize_markers(pred, element_positions={7: (5.0, 5.0)},
                                                     actor_positions=ACTORS), MarkerArray)
    assert ours == msg
    alphas = arrows(msg)
    assert set(alphas) == {"a->b", "b->a", "c->d", "d->c"}  # IGNORING edges draw no arrow
    assert alphas["a->b"] == alphas["b->a"] > alphas["c->d"] == alphas["d->c"] > ARROW_ALPHA_FLOOR
    expected = arrow_alpha([CONF_AB, CONF_CD])
    assert (alphas["a->b"], alphas["c->d"]) == pytest.approx(tuple(expected), abs=1e-6)  # float32 colours
    fox = foxglove_edges(pred)
    assert set(fox) == set(alphas)
    assert {k: a for k, (a, _) in fox.items()} == pytest.approx(alphas, abs=1e-6)  # the same rule
    diag = {name: dict(values) for name, (_, values) in statuses(roundtrip(encode_interactions(pred))).items()}
    for edge, (_, meta) in fox.items():
        assert meta == {"label": label_of(pred, edge), CONFIDENCE_KEY: diag[edge][CONFIDENCE_KEY]}


def test_abstained_labels_draw_no_arrow_and_carry_no_confidence():
    pred = scene(InteractionDecision(0.0, abstain=True))
    assert pred.edge_scores.counts() == (0, 4)  # the four pair-rule labels withheld
    msg = roundtrip(encode_interactions(pred))
    assert deserialize_message(cdr.serialize_interactions(pred), DiagnosticArray) == msg
    assert {s.message for s in msg.status} == {"IGNORING"}
    assert all(len(s.values) == 3 for s in msg.status)  # the three probabilities are still published
    markers = roundtrip(encode_markers(pred, actor_positions=ACTORS))
    assert arrows(markers) == {}
    assert deserialize_message(cdr.serialize_markers(pred, actor_positions=ACTORS), MarkerArray) == markers
    assert foxglove_edges(pred) == {}
