"""Pictures (matplotlib, Agg backend), one module per kind of picture.

* ``predictions``: node ``Predictions`` in the map frame -- a cycle as a PNG, a replay as a GIF
  (``tgn demo``);
* ``batch_scene``: one scene of a dataset ``GraphBatch`` with model outputs -- true vs predicted
  paths (``tgn evaluate``);
* ``counterfactual_panels``: base / perturbed / joint-assignment panels (``tgn whatif``);
* ``dataset_samples``: a packed dataset sample with its rasters, label-comparison examples
  (``tgn_ros.training.dataset_report``);
* ``charts``: bar charts and curves of metrics (``tgn real-eval``, ``tgn evaluate``);
* ``backend``: the deferred matplotlib import.
"""
