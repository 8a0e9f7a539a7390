"""The ``tgn`` commands a user runs (offline), one module per subcommand, each with
``main(argv) -> int``: ``import_data``, ``simulate``, ``build_dataset``, ``train``, ``evaluate``,
``calibrate``, ``ablations``, ``export``, ``real_eval``, ``replay``, ``whatif``, ``demo``,
``demo_scene``. The benchmark commands live in ``tgn_ros.bench``.

May import every stage below it; nothing imports it except ``tgn_ros.cli`` and the benchmarks.
"""
