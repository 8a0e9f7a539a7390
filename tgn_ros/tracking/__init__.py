"""Tracking state: what the node remembers of its inputs between cycles (runs in the node).

* ``track_store``: per-track ring buffers of object observations, input checks, expiry;
  ``input_checks``: the plausibility rules and drop counters it and the light buffer share;
* ``light_buffer``: the latest observed state of every map traffic light;
* ``history``, ``resampling``: the 2 s / 2 Hz history window of each track;
* ``parked_rule``: which tracks are parked (left out of the scene);
* ``recording``: a recorded scenario in core types and its replay into a pipeline (the offline
  jobs feed the same buffers the node does).

May import the base modules (``types``, ``config``, ``geometry``) and ``tgn_ros.scene`` (the map);
never the model, ROS, or any offline stage.
"""
