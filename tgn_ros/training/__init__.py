"""Training data (offline): labelled ``GraphBatch`` samples built from bags through the node's
own pipeline.

* ``dataset``: samples and labels of one recording, ``GraphDataset`` for the DataLoader;
* ``dataset_shards``: the per-scenario shard files; ``augment``: the real-traffic augmentations;
* ``dataset_report``: the Markdown + PNG report of a built dataset;
* ``parallel``: one function over many inputs on local worker processes or Ray (the dataset build).

May import everything below the node (scene, tracking, interactions, pipeline), ``msg_adapters``,
``tgn_ros.evaluation`` and ``tgn_ros.render``; never ROS nodes, jobs or benchmarks.
"""
