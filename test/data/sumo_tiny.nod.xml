<?xml version="1.0" encoding="UTF-8"?>
<!-- Hand-made fixture for test/test_sumo.py: three junctions on an east-west arterial.
     TL (0,0) signalized, ST (150,0) all-way stop, PR (300,0) priority (E-W major, N-S minor). -->
<nodes>
    <node id="TL" x="0.0" y="0.0" type="traffic_light"/>
    <node id="ST" x="150.0" y="0.0" type="allway_stop"/>
    <node id="PR" x="300.0" y="0.0" type="priority"/>
    <node id="W" x="-100.0" y="0.0" type="priority"/>
    <node id="E" x="400.0" y="0.0" type="priority"/>
    <node id="N1" x="0.0" y="100.0" type="priority"/>
    <node id="S1" x="0.0" y="-100.0" type="priority"/>
    <node id="N2" x="150.0" y="100.0" type="priority"/>
    <node id="S2" x="150.0" y="-100.0" type="priority"/>
    <node id="N3" x="300.0" y="100.0" type="priority"/>
    <node id="S3" x="300.0" y="-100.0" type="priority"/>
</nodes>
