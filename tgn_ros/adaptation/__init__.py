"""Site adaptation (offline, ``tgn adapt``): what it takes to fine-tune a model on a user's own
recordings and prove it on held-out ones, beside the stages that do the work (dataset building,
training, calibration, export and evaluation, run by ``tgn_ros.jobs.adapt``).

* ``recordings``: the recordings of a data folder (imported bags, or a TAF-BW folder to import)
  and the checks each must pass before any training (ground truth, length, map);
* ``split``: recordings to train / val / test, never one recording on two sides;
* ``recipe``: the fine-tuning recipe (``AdaptRecipe``) and the early-stopping rule;
* ``mix``: scenes from other built datasets mixed into the training split at a share;
* ``stages``: the stage log that makes a run resumable;
* ``report``: ``report.md`` / ``report.json`` and the plots.

May import everything below the node (scene, tracking, interactions, pipeline, model),
``msg_adapters``, ``tgn_ros.evaluation``, ``tgn_ros.importers``, ``tgn_ros.render`` and
``tgn_ros.training``; never ROS nodes, jobs or benchmarks.
"""
