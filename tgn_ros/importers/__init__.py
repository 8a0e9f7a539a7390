"""Map importers: other map formats -> ``tgn_ros.map_format.MapData``.

* ``opendrive``  OpenDRIVE ``.xodr`` through SUMO's ``netconvert`` and ``tgn_ros.sumo.convert_map``
"""
