"""The model (torch; runs in the node): a ``GraphBatch`` in, per-node futures, edge and light
probabilities out.

* ``tgn`` (TrafficGraphNet: ``encoders``, ``blocks``, ``decoders``), ``baselines`` (paper 4.2),
  ``registry`` (``build_model``), ``config`` (``ModelConfig``), ``base`` (what every model shares);
* ``export`` / ``onnx_export`` / ``onnx_runtime`` / ``backend`` / ``device`` / ``precision``: how a
  model file is written, loaded and run; ``postprocess``: outputs -> ``Predictions``;
  ``kinematic_fallback``: constant velocity where the learned output is not to be trusted;
* ``map_based``: Autoware's map-based predictor (numpy, no torch) for every object, on the lane graph;
* ``losses``, ``teacher_forcing``: used by training only.

May import the base modules, ``tgn_ros.scene`` (the graph batch), ``tgn_ros.interactions`` and
``tgn_ros.predictions``; never tracking, ROS, or any offline stage.
"""
