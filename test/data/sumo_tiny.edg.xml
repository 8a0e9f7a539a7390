<?xml version="1.0" encoding="UTF-8"?>
<!-- E-W arterial: 2 lanes per direction, 13.89 m/s, priority 2.  N-S streets: 1 lane, 11.11 m/s,
     priority 1.  Default lane width 3.2 m. -->
<edges>
    <edge id="W_TL" from="W" to="TL" numLanes="2" speed="13.89" priority="2"/>
    <edge id="TL_W" from="TL" to="W" numLanes="2" speed="13.89" priority="2"/>
    <edge id="TL_ST" from="TL" to="ST" numLanes="2" speed="13.89" priority="2"/>
    <edge id="ST_TL" from="ST" to="TL" numLanes="2" speed="13.89" priority="2"/>
    <edge id="ST_PR" from="ST" to="PR" numLanes="2" speed="13.89" priority="2"/>
    <edge id="PR_ST" from="PR" to="ST" numLanes="2" speed="13.89" priority="2"/>
    <edge id="PR_E" from="PR" to="E" numLanes="2" speed="13.89" priority="2"/>
    <edge id="E_PR" from="E" to="PR" numLanes="2" speed="13.89" priority="2"/>
    <edge id="N1_TL" from="N1" to="TL" numLanes="1" speed="11.11" priority="1"/>
    <edge id="TL_N1" from="TL" to="N1" numLanes="1" speed="11.11" priority="1"/>
    <edge id="S1_TL" from="S1" to="TL" numLanes="1" speed="11.11" priority="1"/>
    <edge id="TL_S1" from="TL" to="S1" numLanes="1" speed="11.11" priority="1"/>
    <edge id="N2_ST" from="N2" to="ST" numLanes="1" speed="11.11" priority="1"/>
    <edge id="ST_N2" from="ST" to="N2" numLanes="1" speed="11.11" priority="1"/>
    <edge id="S2_ST" from="S2" to="ST" numLanes="1" speed="11.11" priority="1"/>
    <edge id="ST_S2" from="ST" to="S2" numLanes="1" speed="11.11" priority="1"/>
    <edge id="N3_PR" from="N3" to="PR" numLanes="1" speed="11.11" priority="1"/>
    <edge id="PR_N3" from="PR" to="N3" numLanes="1" speed="11.11" priority="1"/>
    <edge id="S3_PR" from="S3" to="PR" numLanes="1" speed="11.11" priority="1"/>
    <edge id="PR_S3" from="PR" to="S3" numLanes="1" speed="11.11" priority="1"/>
</edges>
