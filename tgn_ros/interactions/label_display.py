"""How a published interaction label shows its confidence, one rule for every output: its text
in ``~/output/interactions`` (``msg_adapters.outputs`` / ``msg_adapters.cdr``) and in the Foxglove
scene's metadata, and its arrow's opacity in the RViz markers and the Foxglove scene
(``tgn_ros.replay.foxglove_scene``).

The confidence of a label is its pair margin (``ScoredLabels.confidence``, ``interaction_decision``:
the log-odds of the pair interacting, GOING or YIELDING, against IGNORING), so ``sigmoid(confidence)``
is the head's probability that the pair interacts (with one directed edge exactly
``p(GOING) + p(YIELDING)``); the ``predicted_modes`` rule adds the modes' log-odds of the label
to it, a log-odds as well.

* ``published_confidences``: edge index -> ``f"{confidence:.4f}"`` of every edge published GOING /
  YIELDING whose confidence is a finite number (labels without a calibrated rule, the argmax,
  have none: -inf), so an output never holds a non-finite number;
* ``arrow_alpha``: ``ARROW_ALPHA_FLOOR + (1 - ARROW_ALPHA_FLOOR) * sigmoid(confidence)``, in
  ``[ARROW_ALPHA_FLOOR, 1]`` and rising with the confidence: an arrow stays visible however low
  its confidence, and one the head is sure of is opaque.  A confidence that is not a finite
  number (-inf, NaN) gives the floor.  Only GOING / YIELDING edges are drawn (IGNORING ones,
  abstained included, have no arrow).

Shapes: E edges; ``confidence`` (E,) float64.  May import the base modules only.
"""
from __future__ import annotations

from typing import Dict

import numpy as np

from ..types import Interaction
from .interaction_decision import ScoredLabels

CONFIDENCE_KEY = "confidence"  # the key of a published label's confidence in the outputs
ARROW_ALPHA_FLOOR = 0.25  # the alpha of an arrow whose label has no (or a very low) confidence


def published_confidences(scored: ScoredLabels) -> Dict[int, str]:
    """Edge index -> confidence as text (``%.4f``) of every edge ``scored`` labels GOING / YIELDING
    whose confidence is finite (module docstring)."""
    conf = np.asarray(scored.confidence, np.float64).reshape(-1)
    edges = np.nonzero((np.asarray(scored.labels).reshape(-1) != Interaction.IGNORING) & np.isfinite(conf))[0]
    return {int(e): f"{float(conf[e]):.4f}" for e in edges.tolist()}


def arrow_alpha(confidence: np.ndarray) -> np.ndarray:
    """(E,) float64 alpha, finite, of the arrows of labels with confidence ``confidence`` (E,)
    (module docstring)."""
    c = np.asarray(confidence, np.float64).reshape(-1)
    c = np.where(np.isnan(c), -np.inf, c)
    interacts = 0.5 * (1.0 + np.tanh(0.5 * c))  # sigmoid(c), stable for any c; -inf -> 0, +inf -> 1
    return ARROW_ALPHA_FLOOR + (1.0 - ARROW_ALPHA_FLOOR) * interacts
