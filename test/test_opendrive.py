"""tgn_ros.importers.opendrive: an OpenDRIVE file that netconvert writes from the tiny SUMO fixture
(three junctions, one signalized) imports back into a tgn map with its lanes and traffic lights;
a one-road file written here (a line and a quarter circle) gives the lanes its geometry defines."""
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from tgn_ros.importers.opendrive import OpenDriveImportError, import_opendrive
from tgn_ros.jobs.import_data import main as import_main
from tgn_ros.scene.map_format import load_map
from tgn_ros.sumo import run_sumo, sumo_binary
from tgn_ros.sumo.convert_map import convert_net
from tgn_ros.sumo.networks import netconvert_plain
from tgn_ros.types import ElementKind

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def tiny_xodr(tmp_path_factory):
    d = tmp_path_factory.mktemp("opendrive")
    net = netconvert_plain(str(DATA / "sumo_tiny.nod.xml"), str(DATA / "sumo_tiny.edg.xml"), str(d / "tiny.net.xml"))
    xodr = d / "tiny.xodr"
    run_sumo([sumo_binary("netconvert"), "--sumo-net-file", net, "--opendrive-output", str(xodr)], "netconvert to OpenDRIVE")
    return net, xodr


def test_opendrive_import_keeps_lanes_lights_and_the_frame(tiny_xodr, tmp_path):
    net, xodr = tiny_xodr
    out = tmp_path / "tiny.json.gz"
    m = import_opendrive(str(xodr), str(out))
    assert m.name == "tiny" and m.frame_id == "map"
    original = convert_net(net).map
    vehicle_lanes = [l for l in m.lanes if l.allows_vehicles]
    assert len(vehicle_lanes) >= len([l for l in original.lanes if l.allows_vehicles and l.turn is None])
    # the signalized junction TL at (0, 0): one light per approach (four approaches), at the stop lines
    lights = [e for e in m.elements if e.kind == ElementKind.TRAFFIC_LIGHT]
    assert len(lights) == 4
    for e in lights:
        assert 3.0 < np.hypot(*e.position) < 30.0
    # no offset normalisation: the map is in the OpenDRIVE (here: the SUMO net's) frame
    assert np.allclose(m.bounds(), original.bounds(), atol=5.0)
    back = load_map(str(out))
    assert len(back.lanes) == len(m.lanes) and back.light_ids() == m.light_ids()


def test_text_before_the_xml_declaration_is_skipped(tiny_xodr, tmp_path):
    _, xodr = tiny_xodr
    commented = tmp_path / "commented.xodr"
    commented.write_bytes(b"<!-- exported by a tool that writes a comment first -->\n" + xodr.read_bytes())
    m = import_opendrive(str(commented), str(tmp_path / "c.json"))
    assert m.name == "commented" and len(m.light_ids()) == 4


def test_bad_opendrive_files_raise_naming_the_file(tiny_xodr, tmp_path):
    _, xodr = tiny_xodr
    missing = str(tmp_path / "missing.xodr")
    with pytest.raises(OpenDriveImportError, match="missing.xodr.*does not exist"):
        import_opendrive(missing, str(tmp_path / "m.json"))
    other = tmp_path / "other.xodr"
    other.write_text('<?xml version="1.0"?>\n<net/>\n')
    with pytest.raises(OpenDriveImportError, match="no <OpenDRIVE> element"):
        import_opendrive(str(other), str(tmp_path / "o.json"))
    broken = tmp_path / "broken.xodr"
    broken.write_bytes(xodr.read_bytes()[: len(xodr.read_bytes()) // 2])
    with pytest.raises(OpenDriveImportError, match="broken.xodr"):
        import_opendrive(str(broken), str(tmp_path / "b.json"))
    assert not os.path.exists(tmp_path / "b.json")


def test_tgn_import_opendrive_command(tiny_xodr, tmp_path, capsys):
    _, xodr = tiny_xodr
    out = tmp_path / "od.json.gz"
    assert import_main(["opendrive", str(xodr), "--out", str(out)]) == 0
    assert len(load_map(str(out)).lanes) > 0
    bad = tmp_path / "bad.xodr"
    bad.write_text("<OpenDRIVE>")
    assert import_main(["opendrive", str(bad), "--out", str(tmp_path / "x.json.gz")]) == 1
    assert "error" in capsys.readouterr().err


def test_driving_side_from_the_road_rule_else_from_the_lanes(tiny_xodr, tmp_path):
    _, xodr = tiny_xodr
    text = xodr.read_text()
    assert "rule=" not in text
    m = import_opendrive(str(xodr), str(tmp_path / "rh.json"))
    assert m.driving_side == "right" and m.lane_graph == "source"  # inferred from the lanes
    assert any(l.successors for l in m.lanes if l.allows_vehicles)
    rht = tmp_path / "rht.xodr"
    rht.write_text(re.sub(r"<road ", '<road rule="RHT" ', text))
    assert import_opendrive(str(rht), str(tmp_path / "rht.json")).driving_side == "right"
    # netconvert reads every road as right-hand traffic: a left-hand one is refused, not reversed
    lht = tmp_path / "lht.xodr"
    lht.write_text(re.sub(r"<road ", '<road rule="LHT" ', text))
    with pytest.raises(OpenDriveImportError, match='lht.xodr.*rule="LHT".*not supported'):
        import_opendrive(str(lht), str(tmp_path / "lh.json"))
    assert not os.path.exists(tmp_path / "lh.json")


# One road written by hand: reference line from P0 = (10, 20) at heading 0.5 rad, a 50 m line then
# a quarter circle of radius 50 m to the left (curvature +1/50); lane 1 (left, 3.5 m), lanes -1
# (3.5 m) and -2 (3.0 m) on the right.  In right-hand traffic the right lanes drive along the
# reference line and the left one against it.
P0, HEADING, LINE, RADIUS = np.array([10.0, 20.0]), 0.5, 50.0, 50.0
ARC = RADIUS * math.pi / 2
U = np.array([math.cos(HEADING), math.sin(HEADING)])          # along the line
N = np.array([-math.sin(HEADING), math.cos(HEADING)])         # its left normal
P1 = P0 + LINE * U                                            # start of the arc
CENTRE = P1 + RADIUS * N                                      # the arc's centre (it turns left)
# OpenDRIVE lane id -> (lateral offset t of its centre (m, + left), width (m), drives along s)
LANES = {1: (1.75, 3.5, False), -1: (-1.75, 3.5, True), -2: (-5.0, 3.0, True)}
XODR = f"""<?xml version="1.0" standalone="yes"?>
<OpenDRIVE>
  <header revMajor="1" revMinor="4" name="one_road" version="1.00"/>
  <road name="r1" length="{LINE + ARC:.6f}" id="1" junction="-1">
    <link/>
    <planView>
      <geometry s="0.0" x="{P0[0]}" y="{P0[1]}" hdg="{HEADING}" length="{LINE}"><line/></geometry>
      <geometry s="{LINE}" x="{P1[0]:.6f}" y="{P1[1]:.6f}" hdg="{HEADING}" length="{ARC:.6f}">
        <arc curvature="{1 / RADIUS}"/></geometry>
    </planView>
    <lanes>
      <laneSection s="0.0">
        <left><lane id="1" type="driving" level="false"><link/><width sOffset="0.0" a="3.5" b="0" c="0" d="0"/></lane></left>
        <center><lane id="0" type="none" level="false"/></center>
        <right>
          <lane id="-1" type="driving" level="false"><link/><width sOffset="0.0" a="3.5" b="0" c="0" d="0"/></lane>
          <lane id="-2" type="driving" level="false"><link/><width sOffset="0.0" a="3.0" b="0" c="0" d="0"/></lane>
        </right>
      </laneSection>
    </lanes>
  </road>
</OpenDRIVE>
"""
# netconvert writes coordinates with 2 decimals (0.005 m rounding); the arc becomes a polyline
# whose vertices lie on it
GEOMETRY_TOL = 0.01


def _on_reference(t: float, s: float) -> np.ndarray:
    """(2,) the point at arc length ``s`` along the reference line, offset ``t`` to its left."""
    if s <= LINE:
        return P0 + s * U + t * N
    a = (s - LINE) / RADIUS  # angle turned on the arc
    return CENTRE + (RADIUS - t) * (math.sin(a) * U - math.cos(a) * N)


def _angle_on_arc(p: np.ndarray) -> float:
    """Angle (rad) the reference line has turned on the arc where it passes the point ``p``."""
    return math.atan2(float((p - CENTRE) @ U), float(-(p - CENTRE) @ N))


def _offset_of(p: np.ndarray) -> float:
    """Lateral offset (m, + left) of the map point ``p`` from the reference line."""
    along = float((p - P0) @ U)
    if along <= LINE:
        return float((p - P0) @ N)
    return RADIUS - float(np.hypot(*(p - CENTRE)))


def test_opendrive_lane_geometry_and_driving_direction(tmp_path):
    """Each lane's centre line starts and ends where the reference line and the lane widths put
    it, every vertex at its offset (the line's and the circle's), boundaries a lane width apart;
    the right lanes run along s, the left one against it; -2 is the right neighbour of -1."""
    path = tmp_path / "one_road.xodr"
    path.write_text(XODR)
    m = import_opendrive(str(path), str(tmp_path / "one_road.json"))
    assert m.driving_side == "right" and m.elements == []
    assert len(m.lanes) == 3 and all(l.allows_vehicles for l in m.lanes)
    found = {}
    for od_id, (t, width, forward) in LANES.items():
        start, end = (0.0, LINE + ARC) if forward else (LINE + ARC, 0.0)
        lane = min(m.lanes, key=lambda l: np.hypot(*(l.centerline[0] - _on_reference(t, start))))
        found[od_id] = lane.id
        c = lane.centerline
        assert len(c) > 10  # the arc is sampled, not cut short
        np.testing.assert_allclose([_offset_of(p) for p in c], t, atol=GEOMETRY_TOL, err_msg=str(od_id))
        # the end on the line exactly; at the arc's end netconvert offsets the vertex along the
        # normal of the sampled arc's end segment, which moves it up to |t| x (the angle that
        # segment turns) along the lane
        on_line, on_arc = (c[0], (c[-1], c[-2])) if forward else (c[-1], (c[0], c[1]))
        np.testing.assert_allclose(on_line, _on_reference(t, 0.0), atol=GEOMETRY_TOL, err_msg=str(od_id))
        turn = abs(_angle_on_arc(on_arc[0]) - _angle_on_arc(on_arc[1]))
        assert 0 < turn < 0.1
        miss = np.hypot(*(on_arc[0] - _on_reference(t, LINE + ARC)))
        assert miss <= GEOMETRY_TOL + abs(t) * turn, (od_id, miss)
        # direction of travel: along U at the start of the line for a forward lane, against N
        # (the road's heading at its end) for the backward one
        first = (c[1] - c[0]) / np.hypot(*(c[1] - c[0]))
        np.testing.assert_allclose(first, U if forward else -N, atol=turn)
        for b in (lane.left_boundary, lane.right_boundary):
            assert len(b) == len(c)
        np.testing.assert_allclose(np.hypot(*(lane.left_boundary - lane.right_boundary).T), width,
                                   atol=2 * GEOMETRY_TOL, err_msg=str(od_id))
        # the left boundary lies half a width further left in the lane's own direction of travel
        side = 1.0 if forward else -1.0
        np.testing.assert_allclose([_offset_of(p) for p in lane.left_boundary], t + side * width / 2,
                                   atol=GEOMETRY_TOL)
    assert len(set(found.values())) == 3
    by_id = {l.id: l for l in m.lanes}
    assert by_id[found[-1]].right is not None and by_id[found[-1]].right.lane == found[-2]
    assert by_id[found[-2]].left is not None and by_id[found[-2]].left.lane == found[-1]
    assert by_id[found[1]].left is None and by_id[found[1]].right is None  # the opposite direction

