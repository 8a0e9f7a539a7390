"""The scene: map, rasters and the hybrid graph of one cycle (runs in the node).

* ``map_format``: the ``tgn_map`` file format; ``lane_index``: distances to lane centrelines;
* ``rasterizer``: the 7-channel node rasters; ``graph_builder``: a ``SceneSnapshot`` and the map
  -> one ``GraphBatch`` (``graph_batch``: the contract with the model; ``edge_limits``: the
  actor-edge radius and neighbour cap);
* ``builtin_scene``, ``grid_traffic``: maps and traffic made in code (tests, demo, benchmarks).
* ``lanelet2_map``: Lanelet2 ``.osm`` -> map (``tgn import lanelet2`` and the node); ``map_cache``:
  the node's cache of converted ``.osm`` maps.

May import the base modules only; never tracking, the model, ROS, or any offline stage.
"""
