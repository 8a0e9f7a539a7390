"""Interaction decisions: edge probabilities -> one IGNORING / GOING / YIELDING label per edge.

Without a rule (models whose metadata has no ``"interaction_decision"``) every edge takes the
argmax of its own probabilities (``argmax_labels``).  A calibrated rule (``InteractionDecision``,
stored in an exported model's ``meta.json`` by ``tgn calibrate``, which picks it on the
validation split) is one of three:

``"predicted_paths"``: the labels the interaction autolabeler v2 gives the model's predicted
paths (``tgn_ros.interactions.path_interactions``): what the published paths imply.  ``decide`` needs the
paths (``PathInputs``) for it.

``"predicted_modes"``: the same labels on every pair of the two actors' modes, weighted by the
modes' probabilities (``path_interactions.mode_interactions``: ``p_going`` / ``p_yielding``, the
probability that i goes first / gives way); the pair is labelled in the direction of the larger
one (IGNORING when both are 0 or equal).  A single-path model's one path is its only mode
(probability 1): the rule then gives the ``predicted_paths`` labels.  ``decide`` needs the paths
with their modes (``PathInputs.mode_positions`` / ``mode_probs``; without them the one path).

``"pair_margin"``: decides once per unordered actor pair {i, j} from the interaction head's
probabilities on both directed edges, so the two labels are each other's converse by
construction (i GOING j <=> j YIELDING i; IGNORING both ways otherwise):

* ``lp = log(p)`` per edge (probabilities clipped to [1e-12, 1]); with the reverse edge r = (j, i)
  present, the pair scores are the means over the two edges

      s_go  = (lp_ij[GOING]    + lp_ji[YIELDING]) / 2     i goes, j yields
      s_yld = (lp_ij[YIELDING] + lp_ji[GOING])    / 2     j goes, i yields
      s_ign = (lp_ij[IGNORING] + lp_ji[IGNORING]) / 2

  (a pair with one directed edge uses that edge's ``lp`` alone);
* ``margin = logaddexp(s_go, s_yld) - s_ign``; the pair interacts when ``margin > threshold``,
  and then the direction with the larger score wins (ties: the endpoint listed first in sorted
  order goes);
* edges with a traffic-element endpoint (the autolabeler never labels them, so the head's
  output there is untrained) are IGNORING.

Precision gate (version 2 of the stored rule): a published GOING / YIELDING must be right at
least half of the time (``MIN_PRECISION``) on every validation set.  Every label carries a
confidence, the pair margin above (the same number on both edges of a pair; finite on every
actor -> actor edge with finite probabilities, -inf elsewhere), and ``decide_scored`` returns the
rule's candidate labels beside the published ones:

* ``pair_margin``: the threshold is the gate (``margin > threshold``): its labels are the
  candidates;
* ``predicted_paths``: with ``min_confidence`` set, a pair the paths label is published only when
  its pair margin is ``>= min_confidence``; without it every label of the paths is published
  (version 1 rules, stored before the gate existed, read so);
* ``predicted_modes``: the confidence is the pair margin plus the log-odds of the modes' label,
  ``margin + logit(max(p_going, p_yielding))`` (the probability clipped to [1e-6, 1 - 1e-6]; a
  product of the two experts' odds: a pair is published only when the head says it interacts
  and the modes agree on who goes); a label is published when it is ``>= min_confidence``
  (every label without it);
* ``abstain``: no gate reached the precision on every validation set: every edge is IGNORING (its
  three probabilities are still published); the candidates are the rule's labels.

Element pairs (``element_pairs``, version 3 of the stored rule): with it, a label is published
only for a pair whose two vehicles each have a traffic element (light, stop or yield sign) among
their graph neighbours (``element_pair_mask``); the rule does not label the other pairs at all
(IGNORING, no candidates; the path rules then analyse the element pairs only).  The
interactions the rules find between vehicles that no element regulates (free merges, junctions
without signs in the map) are the ones real validation data showed them to get wrong.

``tgn calibrate`` picks the gate as the lowest one whose precision is >= ``MIN_PRECISION`` on
every validation set (``fit_precision_gate``), by default with 95 % confidence (the lower end of
the precision's Wilson interval; ``PRECISION_Z``): the lowest gate whose point estimate reaches it
sits on the bound, and new data land below it about half of the time.

Why one threshold: a weighted cross-entropy with class weights w scales the model's odds by w,
so the prior-corrected pair margin is ``margin - log(sqrt(w_GO w_YLD) / w_IGN)``; the direction
is unchanged by any per-class offset shared by the two edges.  The correction is therefore a
single shift of the threshold (``prior_threshold``), and ``tgn calibrate`` instead fits the
threshold that maximises the GOING / YIELDING macro F1 on the validation split
(``fit_threshold``), reporting the argmax and prior-corrected figures beside it.

Shapes: E directed edges; ``src`` / ``dst`` (E,) node keys (ints or str ids), ``probs`` (E, 3),
``actor_edge`` (E,) bool.  No ROS or torch imports (the node's ``Predictions`` use this).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Mapping, NamedTuple, Optional, Sequence, Tuple

import numpy as np

from ..types import Interaction
from .path_interactions import PathInputs, mode_interactions, path_interactions

META_KEY = "interaction_decision"
PAIR_RULE = "pair_margin"
PATHS_RULE = "predicted_paths"
MODES_RULE = "predicted_modes"
RULES = (PAIR_RULE, PATHS_RULE, MODES_RULE)
PATH_RULES = (PATHS_RULE, MODES_RULE)  # the rules that read the predicted paths
RULE_VERSION = 2  # version 2: ``min_confidence`` and ``abstain`` (version 1 rules are read as ungated)
ELEMENT_PAIRS_VERSION = 3  # version 3: ``element_pairs`` (written only for rules that use it)
READ_VERSIONS = (1, 2, 3)
MIN_PRECISION = 0.5  # a published GOING / YIELDING is right at least this often on every validation set
PRECISION_Z = 1.96  # ... with this confidence (normal quantile; 95 %): ``fit_precision_gate``'s default in tgn calibrate
_IGN, _GO, _YLD = int(Interaction.IGNORING), int(Interaction.GOING), int(Interaction.YIELDING)
_EPS = 1e-12
_MODE_EPS = 1e-6  # the modes' probability is clipped to [_MODE_EPS, 1 - _MODE_EPS] before its logit


@dataclass(frozen=True)
class InteractionDecision:
    """A calibrated rule (module docstring): ``rule`` (``RULES``), ``threshold`` on the pair
    margin (``pair_margin`` only), ``min_confidence``: the gate on the confidence of the
    ``predicted_paths`` / ``predicted_modes`` labels (None: every label published), ``abstain``: publish no GOING /
    YIELDING at all, ``element_pairs``: publish only pairs of vehicles with a traffic element
    neighbour each, and a free JSON dict ``fitted`` saying how it was chosen (split, data,
    figures of the candidates)."""

    threshold: float = 0.0
    fitted: Dict[str, Any] = field(default_factory=dict)
    rule: str = PAIR_RULE
    min_confidence: Optional[float] = None
    abstain: bool = False
    element_pairs: bool = False

    def __post_init__(self):
        if self.rule not in RULES:
            raise ValueError(f"interaction_decision: rule must be one of {RULES}, got {self.rule!r}")
        if not isinstance(self.threshold, (int, float)) or isinstance(self.threshold, bool) \
                or not math.isfinite(float(self.threshold)):
            raise ValueError(f"interaction_decision: threshold must be a finite number, got {self.threshold!r}")
        if not isinstance(self.fitted, dict):
            raise ValueError("interaction_decision: 'fitted' must be a JSON object")
        if self.min_confidence is not None:
            if self.rule not in PATH_RULES:
                raise ValueError("interaction_decision: min_confidence is the gate of the rules "
                                 f"{', '.join(PATH_RULES)}")
            if not isinstance(self.min_confidence, (int, float)) or isinstance(self.min_confidence, bool) \
                    or not math.isfinite(float(self.min_confidence)):
                raise ValueError(f"interaction_decision: min_confidence must be a finite number, "
                                 f"got {self.min_confidence!r}")
        if not isinstance(self.abstain, bool):
            raise ValueError(f"interaction_decision: abstain must be true or false, got {self.abstain!r}")
        if not isinstance(self.element_pairs, bool):
            raise ValueError(f"interaction_decision: element_pairs must be true or false, got {self.element_pairs!r}")

    @property
    def gated(self) -> bool:
        """Some of the rule's labels may be withheld (the paths' gate, ``element_pairs`` or ``abstain``)."""
        return self.abstain or self.min_confidence is not None or self.element_pairs

    @property
    def needs_paths(self) -> bool:
        """``decide`` needs the predicted paths (``PathInputs``)."""
        return self.rule in PATH_RULES

    @property
    def needs_modes(self) -> bool:
        """``decide`` reads the paths' modes (``PathInputs.mode_positions`` / ``mode_probs``)."""
        return self.rule == MODES_RULE

    def describe(self) -> str:
        """One line for reports: the rule and its parameters."""
        text = self._describe_rule()
        if self.element_pairs and not self.abstain:
            text = text[:-1] + "; pairs with a traffic element neighbour each)"
        return text

    def _describe_rule(self) -> str:
        if self.abstain:
            return f"calibrated to abstain (no {self.rule} gate reached precision {MIN_PRECISION:g} on validation)"
        if self.rule == PATHS_RULE:
            gate = "" if self.min_confidence is None else f", pair margin >= {self.min_confidence:.3f}"
            return f"calibrated (autolabeler v2 on the predicted paths{gate})"
        if self.rule == MODES_RULE:
            gate = "" if self.min_confidence is None else f", confidence >= {self.min_confidence:.3f}"
            return f"calibrated (autolabeler v2 on every pair of modes, weighted by their probabilities{gate})"
        return f"calibrated (threshold {self.threshold:.3f})"

    def to_meta(self) -> Dict[str, Any]:
        d: Dict[str, Any] = {"rule": self.rule,
                             "version": ELEMENT_PAIRS_VERSION if self.element_pairs else RULE_VERSION}
        if self.rule == PAIR_RULE:
            d["threshold"] = float(self.threshold)
        if self.min_confidence is not None:
            d["min_confidence"] = float(self.min_confidence)
        d["abstain"] = bool(self.abstain)
        if self.element_pairs:
            d["element_pairs"] = True
        d["fitted"] = dict(self.fitted)
        return d

    @classmethod
    def from_meta(cls, meta: Optional[Mapping[str, Any]]) -> Optional["InteractionDecision"]:
        """The rule in a model's ``meta.json`` dict, None when it has none; ValueError when malformed."""
        if not meta or META_KEY not in meta or meta[META_KEY] is None:
            return None
        d = meta[META_KEY]
        if not isinstance(d, Mapping):
            raise ValueError(f"{META_KEY} must be a JSON object, got {type(d).__name__}")
        if d.get("rule") not in RULES or d.get("version") not in READ_VERSIONS:
            raise ValueError(f"{META_KEY}: unsupported rule {d.get('rule')!r} version {d.get('version')!r} "
                             f"(this code reads {', '.join(map(repr, RULES))} versions "
                             f"{', '.join(map(str, READ_VERSIONS))})")
        if d["rule"] == PAIR_RULE and "threshold" not in d:
            raise ValueError(f"{META_KEY}: no 'threshold'")
        gated = d["version"] >= 2
        return cls(threshold=d.get("threshold", 0.0), fitted=dict(d.get("fitted") or {}), rule=d["rule"],
                   min_confidence=d.get("min_confidence") if gated else None,
                   abstain=d.get("abstain", False) if gated else False,
                   element_pairs=d.get("element_pairs", False) if d["version"] >= ELEMENT_PAIRS_VERSION else False)


class ScoredLabels(NamedTuple):
    """``decide_scored``'s result, per edge (E,): ``labels`` int64 the published ``Interaction``;
    ``confidence`` float64 the pair margin, with the modes' log-odds added for ``predicted_modes``
    (module docstring; -inf on edges without one);
    ``candidates`` int64 the rule's labels before its gate and ``abstain``."""

    labels: np.ndarray
    confidence: np.ndarray
    candidates: np.ndarray

    def counts(self) -> Tuple[int, int]:
        """(published, abstained): edges labelled GOING or YIELDING, and edges whose candidate
        label was one of these but were published IGNORING."""
        lab, cand = np.asarray(self.labels), np.asarray(self.candidates)
        published = int(np.count_nonzero(lab != _IGN))
        return published, int(np.count_nonzero((cand != _IGN) & (lab == _IGN)))


def argmax_labels(probs: np.ndarray) -> np.ndarray:
    """(E,) int64 argmax per edge of ``probs`` (E, 3)."""
    probs = np.asarray(probs)
    return np.argmax(probs, axis=1).astype(np.int64) if len(probs) else np.zeros((0,), np.int64)


def prior_threshold(class_weights: Sequence[float]) -> float:
    """Threshold equivalent to undoing a weighted cross-entropy's class weights (module docstring)."""
    w = np.asarray(class_weights, np.float64)
    if w.shape != (3,) or not np.all(np.isfinite(w)) or not np.all(w > 0):
        raise ValueError(f"class weights must be 3 finite positive numbers, got {class_weights!r}")
    return float(0.5 * (math.log(w[_GO]) + math.log(w[_YLD])) - math.log(w[_IGN]))


def pair_margins(src: Sequence, dst: Sequence, probs: np.ndarray,
                 actor_edge: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Per directed edge: the pair margin (E,) float64 and the label it gets when the pair
    interacts (E,) int64 (GOING or YIELDING; converse on the reverse edge).

    Self-edges, non-actor edges and edges with non-finite probabilities get margin -inf.
    """
    probs = np.asarray(probs, np.float64).reshape(-1, 3)
    e_n = probs.shape[0]
    margin = np.full((e_n,), -np.inf)
    direction = np.full((e_n,), _GO, np.int64)
    if e_n == 0:
        return margin, direction
    if len(src) != e_n or len(dst) != e_n:
        raise ValueError(f"pair_margins: {len(src)} sources and {len(dst)} destinations for {e_n} edges")
    _, codes = np.unique(np.concatenate([np.asarray(src), np.asarray(dst)]), return_inverse=True)
    codes = codes.reshape(-1).astype(np.int64)
    s, d = codes[:e_n], codes[e_n:]
    n = int(codes.max()) + 1
    finite = np.all(np.isfinite(probs), axis=1)
    usable = (s != d) & finite
    if actor_edge is not None:
        usable &= np.asarray(actor_edge, bool).reshape(e_n)
    lp = np.log(np.clip(np.where(finite[:, None], probs, 1.0), _EPS, 1.0))
    # reverse edge of each edge (the first usable one with the swapped key), -1 when absent
    key = np.where(usable, s * n + d, -1)
    order = np.argsort(key, kind="stable")
    sk = key[order]
    want = d * n + s
    pos = np.clip(np.searchsorted(sk, want), 0, e_n - 1)
    rev = np.where(usable & (sk[pos] == want), order[pos], -1)
    has_rev = rev >= 0
    r = np.where(has_rev, rev, np.arange(e_n))
    half = np.where(has_rev, 0.5, 1.0)
    # scores of "this edge's source goes" / "... yields" / ignoring (single edge: its own lp)
    s_go = half * (lp[:, _GO] + np.where(has_rev, lp[r, _YLD], 0.0))
    s_yld = half * (lp[:, _YLD] + np.where(has_rev, lp[r, _GO], 0.0))
    s_ign = half * (lp[:, _IGN] + np.where(has_rev, lp[r, _IGN], 0.0))
    m = np.logaddexp(s_go, s_yld) - s_ign
    margin = np.where(usable, m, -np.inf)
    # direction decided in the canonical orientation (lower code = source) so ties stay consistent
    canonical = s < d
    go_canon = np.where(canonical, s_go >= s_yld, s_yld >= s_go)  # the lower-code endpoint goes
    source_goes = np.where(canonical, go_canon, ~go_canon)
    direction = np.where(source_goes, _GO, _YLD).astype(np.int64)
    return margin, direction


def element_pair_mask(src: np.ndarray, dst: np.ndarray, is_element: np.ndarray) -> np.ndarray:
    """(E,) bool: both endpoints of the edge are actors with a traffic element among their graph
    neighbours (an edge to or from an element).  ``src`` / ``dst`` (E,) node codes, ``is_element``
    (K,) bool per code."""
    src = np.asarray(src, np.int64).reshape(-1)
    dst = np.asarray(dst, np.int64).reshape(-1)
    is_element = np.asarray(is_element, bool).reshape(-1)
    near = np.zeros(is_element.shape, bool)
    near[src[is_element[dst]]] = True
    near[dst[is_element[src]]] = True
    near &= ~is_element
    return near[src] & near[dst]


def decide(src: Optional[Sequence], dst: Optional[Sequence], probs: np.ndarray,
           decision: Optional[InteractionDecision], actor_edge: Optional[np.ndarray] = None,
           paths: Optional[PathInputs] = None, element_pair: Optional[np.ndarray] = None) -> np.ndarray:
    """(E,) int64 ``Interaction`` per edge: argmax without a rule, else the rule's published
    labels (``decide_scored``)."""
    if decision is None:
        return argmax_labels(probs)
    if decision.rule == PATHS_RULE and not decision.gated:  # version 1 rule: no margins needed
        return _path_labels(paths, actor_edge)
    return decide_scored(src, dst, probs, decision, actor_edge, paths, element_pair).labels


def _path_labels(paths: Optional[PathInputs], actor_edge: Optional[np.ndarray]) -> np.ndarray:
    if paths is None:
        raise ValueError("interaction rule 'predicted_paths' needs the predicted paths")
    labels = path_interactions(paths)
    if actor_edge is not None:
        labels = np.where(np.asarray(actor_edge, bool).reshape(-1), labels, _IGN)
    return labels.astype(np.int64)


def mode_labels(paths: Optional[PathInputs], actor_edge: Optional[np.ndarray]) -> Tuple[np.ndarray, np.ndarray]:
    """The ``predicted_modes`` rule's labels (E,) int64 and the probability (E,) float64 of each
    edge's label under the modes (``mode_interactions``; 0 on IGNORING edges)."""
    if paths is None:
        raise ValueError("interaction rule 'predicted_modes' needs the predicted paths")
    p_go, p_yld = mode_interactions(paths)
    labels = np.where(p_go > p_yld, _GO, np.where(p_yld > p_go, _YLD, _IGN)).astype(np.int64)
    if actor_edge is not None:
        labels = np.where(np.asarray(actor_edge, bool).reshape(-1), labels, _IGN)
    return labels, np.where(labels != _IGN, np.maximum(p_go, p_yld), 0.0)


def decide_scored(src: Optional[Sequence], dst: Optional[Sequence], probs: np.ndarray,
                  decision: InteractionDecision, actor_edge: Optional[np.ndarray] = None,
                  paths: Optional[PathInputs] = None, element_pair: Optional[np.ndarray] = None) -> ScoredLabels:
    """The published labels, their confidence and the rule's candidates (``ScoredLabels``,
    module docstring).  ``paths``: required by ``predicted_paths``; its endpoint rows stand in
    for ``src`` / ``dst`` (and ``actor_edge``) when those are None.  ``element_pair`` (E,) bool
    (``element_pair_mask``): required by a rule with ``element_pairs``."""
    if src is None or dst is None:
        if paths is None:
            raise ValueError("decide_scored: the edge endpoints (src / dst, or paths) are needed")
        src = np.asarray(paths.src_rows, np.int64).reshape(-1)
        dst = np.asarray(paths.dst_rows, np.int64).reshape(-1)
        if actor_edge is None:
            actor_edge = (src >= 0) & (dst >= 0)
    margin, direction = pair_margins(src, dst, probs, actor_edge)
    if decision.element_pairs:
        if element_pair is None:
            raise ValueError("interaction rule with element_pairs needs the edges' element_pair mask")
        element_pair = np.asarray(element_pair, bool).reshape(-1)
        if paths is not None:  # the path rules label the element pairs only
            paths = paths._replace(src_rows=np.where(element_pair, paths.src_rows, -1),
                                   dst_rows=np.where(element_pair, paths.dst_rows, -1))
    if decision.needs_modes:
        candidates, p_label = mode_labels(paths, actor_edge)
        p_label = np.clip(p_label, _MODE_EPS, 1.0 - _MODE_EPS)
        margin = margin + np.log(p_label) - np.log1p(-p_label)
        keep = np.ones(margin.shape, bool) if decision.min_confidence is None \
            else margin >= float(decision.min_confidence)
    elif decision.needs_paths:
        candidates = _path_labels(paths, actor_edge)
        keep = np.ones(margin.shape, bool) if decision.min_confidence is None \
            else margin >= float(decision.min_confidence)
    else:  # the threshold is the rule itself: its labels are the candidates
        candidates = np.where(margin > float(decision.threshold), direction, _IGN).astype(np.int64)
        keep = np.ones(margin.shape, bool)
    if decision.element_pairs:
        candidates = np.where(element_pair, candidates, _IGN).astype(np.int64)
    if decision.abstain:
        keep = np.zeros(margin.shape, bool)
    labels = np.where(keep, candidates, _IGN).astype(np.int64)
    return ScoredLabels(labels, margin, candidates)


def labels_at(margin: np.ndarray, direction: np.ndarray, threshold: float) -> np.ndarray:
    """(E,) labels of precomputed ``pair_margins`` at ``threshold``."""
    return np.where(np.asarray(margin) > float(threshold), np.asarray(direction), _IGN).astype(np.int64)


def fit_threshold(margin: np.ndarray, direction: np.ndarray, labels: np.ndarray,
                  missed: Optional[np.ndarray] = None) -> Tuple[float, float]:
    """The threshold maximising the GOING / YIELDING macro F1 of ``labels_at`` -> (threshold, F1).

    ``margin`` / ``direction`` (E,) from ``pair_margins`` and ``labels`` (E,) autolabels (>= 0) of
    the labelled edges; ``missed`` (3,) labelled edges outside the model's graph (always predicted
    IGNORING: they count as false negatives).  Exact sweep over every distinct margin; the
    threshold returned lies half-way between the last margin kept and the next lower one.
    ValueError without a GOING or YIELDING label.
    """
    margin = np.asarray(margin, np.float64).reshape(-1)
    direction = np.asarray(direction, np.int64).reshape(-1)
    labels = np.asarray(labels, np.int64).reshape(-1)
    if not (margin.shape == direction.shape == labels.shape):
        raise ValueError("fit_threshold: margin, direction and labels must have the same length")
    extra = np.zeros(3, np.int64) if missed is None else np.asarray(missed, np.int64).reshape(3)
    pos_go = int(np.sum(labels == _GO) + extra[_GO])
    pos_yld = int(np.sum(labels == _YLD) + extra[_YLD])
    if pos_go + pos_yld == 0:
        raise ValueError("fit_threshold: no GOING / YIELDING labels to fit on")
    keep = np.isfinite(margin)
    m, dr, y = margin[keep], direction[keep], labels[keep]
    order = np.argsort(-m, kind="stable")
    m, dr, y = m[order], dr[order], y[order]
    # counts with the first k edges (largest margins) predicted as their direction, k = 0..K
    tp_go = np.concatenate([[0], np.cumsum((dr == _GO) & (y == _GO))])
    tp_yld = np.concatenate([[0], np.cumsum((dr == _YLD) & (y == _YLD))])
    pp_go = np.concatenate([[0], np.cumsum(dr == _GO)])
    pp_yld = np.concatenate([[0], np.cumsum(dr == _YLD)])
    f_go = np.where(pp_go + pos_go > 0, 2.0 * tp_go / np.maximum(pp_go + pos_go, 1), 0.0)
    f_yld = np.where(pp_yld + pos_yld > 0, 2.0 * tp_yld / np.maximum(pp_yld + pos_yld, 1), 0.0)
    macro = 0.5 * (f_go + f_yld)
    # only cut between distinct margins: k valid where k == K or m[k-1] > m[k]
    valid = np.ones(len(m) + 1, bool)
    if len(m):
        valid[1:-1] = m[:-1] > m[1:]
    k = int(np.flatnonzero(valid)[np.argmax(macro[valid])])
    if len(m) == 0:
        thr = 0.0
    elif k == 0:
        thr = float(m[0]) + 1.0
    elif k == len(m):
        thr = float(m[-1]) - 1.0
    else:
        thr = 0.5 * (float(m[k - 1]) + float(m[k]))
    return thr, float(macro[k])


def wilson_lower_bound(right: np.ndarray, n: np.ndarray, z: float) -> np.ndarray:
    """Lower end of the Wilson score interval of a precision ``right / n`` (elementwise; ``z`` the
    normal quantile of the confidence, 1.96 for 95 %); 1 where ``n`` is 0 (nothing published)."""
    right = np.asarray(right, np.float64)
    n = np.asarray(n, np.float64)
    safe = np.maximum(n, 1.0)
    p = right / safe
    z2 = z * z
    lb = (p + z2 / (2 * safe) - z * np.sqrt(p * (1 - p) / safe + z2 / (4 * safe * safe))) / (1 + z2 / safe)
    return np.where(n > 0, lb, 1.0)


def fit_precision_gate(sets: Sequence[Tuple[np.ndarray, np.ndarray, np.ndarray]],
                       min_precision: float = MIN_PRECISION, z: float = 0.0) -> Optional[float]:
    """The lowest gate g whose published labels (a candidate published where its confidence > g)
    have GOING and YIELDING precision >= ``min_precision`` on every set; None when no gate that
    publishes anything reaches it (the rule abstains).

    ``sets``: per validation set (``confidence`` (N,), ``candidates`` (N,), ``labels`` (N,)) of its
    labelled edges (``labels`` >= 0 autolabels).  A class a set publishes nothing of counts as
    precise there (no wrong label published).  The gate returned lies half-way between the lowest
    confidence kept and the next lower candidate confidence (1 below it when there is none).
    ``z`` > 0: the precision counts by the lower end of its Wilson score interval
    (``wilson_lower_bound``; ``z`` = 1.96: 95 % confidence), so a set's few lucky labels or a
    precision that sits on ``min_precision`` do not pass; 0: by the point estimate.
    """
    cands = []
    for conf, cand, lab in sets:
        conf = np.asarray(conf, np.float64).reshape(-1)
        cand = np.asarray(cand, np.int64).reshape(-1)
        lab = np.asarray(lab, np.int64).reshape(-1)
        if not (conf.shape == cand.shape == lab.shape):
            raise ValueError("fit_precision_gate: confidence, candidates and labels must have the same length")
        cands.append((conf, cand, lab))
    values = np.unique(np.concatenate([c[(k != _IGN) & np.isfinite(c)] for c, k, _ in cands] or [np.zeros(0)]))[::-1]
    if not len(values):
        return None
    ok = np.ones(len(values), bool)  # ok[k]: publishing confidence >= values[k] is precise on every set
    for conf, cand, lab in cands:
        for cls in (_GO, _YLD):
            sel = (cand == cls) & np.isfinite(conf)
            c = np.sort(conf[sel])[::-1]
            right = (lab[sel] == cls)[np.argsort(-conf[sel], kind="stable")]
            tp = np.concatenate([[0], np.cumsum(right)])
            n = np.searchsorted(-c, -values, side="right")  # published at each value
            if z > 0:  # the precision's lower confidence bound must reach it
                ok &= (n == 0) | (wilson_lower_bound(tp[n], n, z) >= min_precision)
            else:
                ok &= (n == 0) | (tp[n] >= min_precision * n)
    if not ok.any():
        return None
    k = int(np.flatnonzero(ok)[-1])
    return float(values[k]) - 1.0 if k == len(values) - 1 else 0.5 * (float(values[k]) + float(values[k + 1]))
