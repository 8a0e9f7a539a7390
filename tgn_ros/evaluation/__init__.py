"""Evaluation (offline): one library computes every metric of every job.

* ``batch_metrics``: ``Accumulator`` over dataset batches (``tgn evaluate``, ``tgn calibrate``);
* ``samples``, ``subsets``, ``kinematic``: per-sample errors of models and kinematic baselines on
  recordings, by subset (``tgn real-eval``);
* ``map_baseline``: the map-based baseline (Autoware's ``map_based_prediction``,
  ``tgn_ros.model.map_based``) beside the kinematic ones in every job: its most likely path and the
  best of its paths (minADE / minFDE);
* ``replay_metrics``, ``ground_truth``: metrics of a replay's published predictions against the
  recorded futures (``tgn replay --metrics``, ``tgn demo``);
* ``speed_bands``: the errors of every job by speed band, with the along- / cross-track error at 6 s;
* ``runner``: a recording through the node's ``Predictor``, cycle by cycle.

May import everything below it that runs in the node and ``msg_adapters``; never ROS nodes, jobs
or benchmarks.
"""
