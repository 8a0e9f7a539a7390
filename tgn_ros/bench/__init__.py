"""Benchmarks (offline): the harnesses behind ``tgn bench-*`` and ``tgn soak`` (figures, not
pass / fail) and their inputs.

* ``graph``, ``node`` (+ ``node_measure``, ``node_report``), ``latency`` (+ ``latency_report``),
  ``input_limit`` (+ ``bad_input_schedule``), ``soak``: one module per benchmark command;
* ``node_process``: the node and a probe as child processes;
* ``ros``: the probe processes that feed a running node over DDS (they import rclpy).

May import anything in the package, including ``tgn_ros.jobs`` (the replay it times); nothing in
the package imports it except ``tgn_ros.cli``.
"""
