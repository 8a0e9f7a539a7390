"""Probe processes of the DDS benchmarks (rclpy): ``latency_probe`` (``tgn bench-latency``) and
``bad_input_probe`` (``tgn bench-input-limit``), each run as ``python -m`` beside a ``tgn_node``."""
