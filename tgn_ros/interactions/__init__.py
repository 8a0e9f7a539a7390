"""Interaction labels of actor -> actor edges: the autolabelers and the published decision.

* ``autolabel`` (v1, paper 3.2), ``autolabel_v2``, ``autolabel_geometry``: labels from future paths,
  for training data and metrics;
* ``interaction_decision``: edge probabilities -> one IGNORING / GOING / YIELDING label per edge
  (runs in the node); ``path_interactions``: its ``predicted_paths`` and ``predicted_modes`` rules;
* ``label_display``: how a published label shows its confidence in the outputs (its text, its
  arrow's opacity in the RViz markers and the Foxglove scene).

May import the base modules only.
"""
