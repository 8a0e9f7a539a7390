"""tgn import: Lanelet2 map, INTERACTION-format tracks, J2735 signal phases -> map + input bag."""
import math
import os

import numpy as np
import pytest

from msg_adapters.scenario import read_scenario
from tgn_ros.scene.lanelet2_map import Lanelet2CoordinatesError, Lanelet2ImportError, import_lanelet2
from tgn_ros.importers.recording import import_track_file, local_projector
from tgn_ros.importers.signal_phases import (approach_state, crossing_lanes, element_states, read_kml_lanes,
                                             read_signal_phases, signal_elements, turn_deg)
from tgn_ros.importers.tracks_csv import TrackCsvError, check_tracks, read_tracks_csv
from tgn_ros.jobs.import_data import main as import_main
from tgn_ros.scene.map_format import load_map, save_map
from tgn_ros.types import ElementKind, LightState, ObjectObservation, TrackEnd

LAT0, LON0 = 49.0, 8.4
M_PER_DEG_LAT = 111_200.0
M_PER_DEG_LON = 111_200.0 * math.cos(math.radians(LAT0))


def _ll(x, y):
    return LAT0 + y / M_PER_DEG_LAT, LON0 + x / M_PER_DEG_LON


def write_osm(path, with_light=True):
    """Two eastbound lanelets in a row (0..50 m, 50..100 m; 3.5 m wide), kerb on the right, a
    painted line on the left, and a traffic light with a stop line at x = 50 on the first."""
    nodes, ways, rels = [], [], []
    nid = [0]

    def node(x, y):
        nid[0] -= 1
        lat, lon = _ll(x, y)
        nodes.append(f"<node id='{nid[0]}' lat='{lat:.10f}' lon='{lon:.10f}'/>")
        return nid[0]

    def way(wid, ids, tags):
        nd = "".join(f"<nd ref='{i}'/>" for i in ids)
        tg = "".join(f"<tag k='{k}' v='{v}'/>" for k, v in tags.items())
        ways.append(f"<way id='{wid}'>{nd}{tg}</way>")

    left = [node(x, 1.75) for x in (0, 25, 50, 75, 100)]
    right = [node(x, -1.75) for x in (0, 25, 50, 75, 100)]
    way(101, left[:3], {"type": "line_thin", "subtype": "dashed"})
    way(102, right[:3], {"type": "curbstone"})
    way(103, left[2:], {"type": "line_thin", "subtype": "dashed"})
    way(104, right[2:], {"type": "curbstone"})
    stop = [node(50, -1.75), node(50, 1.75)]
    way(105, stop, {"type": "stop_line"})
    light = [node(52, 3), node(52, 3.5)]
    way(106, light, {"type": "traffic_light", "subtype": "red_yellow_green"})
    reg = ("<member type='relation' ref='300' role='regulatory_element'/>" if with_light else "")
    rels.append(f"<relation id='201'><member type='way' ref='101' role='left'/><member type='way' ref='102' "
                f"role='right'/>{reg}<tag k='type' v='lanelet'/><tag k='subtype' v='road'/>"
                f"<tag k='one_way' v='yes'/></relation>")
    rels.append("<relation id='202'><member type='way' ref='103' role='left'/><member type='way' ref='104' "
                "role='right'/><tag k='type' v='lanelet'/><tag k='subtype' v='road'/><tag k='one_way' v='yes'/>"
                "</relation>")
    if with_light:
        rels.append("<relation id='300'><member type='way' ref='106' role='refers'/><member type='way' ref='105' "
                    "role='ref_line'/><tag k='type' v='regulatory_element'/><tag k='subtype' v='traffic_light'/>"
                    "</relation>")
    with open(path, "w") as f:
        f.write("<?xml version='1.0' encoding='UTF-8'?>\n<osm version='0.6'>" + "".join(nodes + ways + rels) + "</osm>")


def write_tracks(path, rows, header="track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width"):
    with open(path, "w") as f:
        f.write(header + "\n")
        for r in rows:
            f.write(",".join(str(v) for v in r) + "\n")


def straight_rows(track=1, speed=8.0, n=60, x0=5.0, psi=0.0, agent="Car"):
    return [(track, k, 100 * k, agent, x0 + speed * 0.1 * k * math.cos(psi), speed * 0.1 * k * math.sin(psi),
             speed * math.cos(psi), speed * math.sin(psi), psi, 4.5, 1.8) for k in range(n)]


@pytest.fixture()
def osm(tmp_path):
    p = tmp_path / "map.osm"
    write_osm(p)
    return str(p)


def test_lanelet2_lanes_markers_and_light(osm):
    m = import_lanelet2(osm, origin=(LAT0, LON0))
    assert m.projection == {"type": "local_cartesian", "origin_lat": LAT0, "origin_lon": LON0}
    lanes = {l.id: l for l in m.lanes}
    assert set(lanes) == {"201", "202"}
    l = lanes["201"]
    assert l.allows_vehicles and l.left_is_marker and not l.right_is_marker
    np.testing.assert_allclose(l.centerline[[0, -1]], [[0, 0], [50, 0]], atol=0.2)
    np.testing.assert_allclose(l.left_boundary[:, 1], 1.75, atol=0.1)
    (e,) = m.elements
    assert e.id == 300 and e.kind == ElementKind.TRAFFIC_LIGHT
    np.testing.assert_allclose(e.position, [50, 0], atol=0.3)      # where the lanelet meets the stop line
    np.testing.assert_allclose(e.control_regions[0].end, [100, 0], atol=0.3)  # end of the successor
    assert abs(e.heading) < 0.02  # eastbound


def write_osm_graph(path):
    """Eastbound lanelets 201 -> 202 (0..50, 50..100 m, 36 km/h on 201), 203 left of 201 behind a
    dashed line, 204 westbound left of 203 behind a solid line, crosswalk 205 over them at x = 60..63."""
    nodes, ways, rels = [], [], []
    nid = [0]

    def line(wid, pts, tags):
        ids = []
        for x, y in pts:
            nid[0] -= 1
            lat, lon = _ll(x, y)
            nodes.append(f"<node id='{nid[0]}' lat='{lat:.10f}' lon='{lon:.10f}'/>")
            ids.append(nid[0])
        tg = "".join(f"<tag k='{k}' v='{v}'/>" for k, v in tags.items())
        ways.append(f"<way id='{wid}'>{''.join(f'<nd ref={chr(39)}{i}{chr(39)}/>' for i in ids)}{tg}</way>")
        return ids

    dashed = {"type": "line_thin", "subtype": "dashed"}
    # shared ways so the routing graph sees the lanelets as neighbours / successors
    a = line(101, [(0, 1.75), (25, 1.75), (50, 1.75)], dashed)
    line(102, [(0, -1.75), (25, -1.75), (50, -1.75)], {"type": "curbstone"})
    # 202 reuses the end nodes of 101 / 102 as its start (same node ids)
    b_left = [a[-1]]
    for x in (75, 100):
        nid[0] -= 1
        lat, lon = _ll(x, 1.75)
        nodes.append(f"<node id='{nid[0]}' lat='{lat:.10f}' lon='{lon:.10f}'/>")
        b_left.append(nid[0])
    ways.append("<way id='103'>" + "".join(f"<nd ref='{i}'/>" for i in b_left) +
                "<tag k='type' v='line_thin'/><tag k='subtype' v='dashed'/></way>")
    r_end = int(ways[1].split("<nd ref='")[3].split("'")[0])
    b_right = [r_end]
    for x in (75, 100):
        nid[0] -= 1
        lat, lon = _ll(x, -1.75)
        nodes.append(f"<node id='{nid[0]}' lat='{lat:.10f}' lon='{lon:.10f}'/>")
        b_right.append(nid[0])
    ways.append("<way id='104'>" + "".join(f"<nd ref='{i}'/>" for i in b_right) + "<tag k='type' v='curbstone'/></way>")
    line(105, [(0, 5.25), (25, 5.25), (50, 5.25)], {"type": "line_thin", "subtype": "solid"})
    line(106, [(50, 8.75), (25, 8.75), (0, 8.75)], {"type": "curbstone"})
    line(107, [(60, -1.75), (60, 8.75)], {"type": "line_thin", "subtype": "dashed"})
    line(108, [(63, -1.75), (63, 8.75)], {"type": "line_thin", "subtype": "dashed"})

    def lanelet(rid, left, right, sub="road", extra=""):
        rels.append(f"<relation id='{rid}'><member type='way' ref='{left}' role='left'/><member type='way' "
                    f"ref='{right}' role='right'/><tag k='type' v='lanelet'/><tag k='subtype' v='{sub}'/>"
                    f"<tag k='one_way' v='yes'/>{extra}</relation>")

    lanelet(201, 101, 102, extra="<tag k='speed_limit' v='36'/>")
    lanelet(202, 103, 104)
    lanelet(203, 105, 101)
    rels.append("<relation id='204'><member type='way' ref='106' role='left'/><member type='way' ref='105' "
                "role='right'/><tag k='type' v='lanelet'/><tag k='subtype' v='road'/><tag k='one_way' v='yes'/>"
                "</relation>")
    lanelet(205, 107, 108, sub="crosswalk")
    with open(path, "w") as f:
        f.write("<?xml version='1.0' encoding='UTF-8'?>\n<osm version='0.6'>" + "".join(nodes + ways + rels) + "</osm>")


def test_lanelet2_lane_graph_neighbours_crosswalk_and_side(tmp_path):
    p = tmp_path / "graph.osm"
    write_osm_graph(p)
    m = import_lanelet2(str(p), origin=(LAT0, LON0))
    lanes = m.lane_by_id()
    assert m.lane_graph == "source" and m.driving_side == "right"  # the westbound lane lies on the left
    assert lanes["201"].successors == ["202"] and lanes["202"].predecessors == ["201"]
    assert lanes["201"].left.lane == "203" and lanes["201"].left.lane_change      # dashed line
    assert lanes["203"].right.lane == "201" and lanes["203"].right.lane_change
    assert lanes["201"].speed_limit == pytest.approx(10.0) and lanes["202"].speed_limit is None
    assert not lanes["205"].allows_vehicles
    (c,) = m.crosswalks
    assert c.id == "205" and c.light_id is None and len(c.polygon) == 4
    np.testing.assert_allclose(c.centerline[[0, -1], 0], 61.5, atol=0.3)  # the test's flat-earth lat/lon
    back = load_map(_saved(m, tmp_path))
    assert back.lane_by_id()["201"].left == lanes["201"].left


def test_lanelet2_two_way_lanelets_link_their_inverted_lanes(tmp_path):
    p = tmp_path / "two_way.osm"
    write_osm(p, with_light=False)
    p.write_text(p.read_text().replace("<tag k='one_way' v='yes'/>", "<tag k='one_way' v='no'/>"))
    lanes = import_lanelet2(str(p), origin=(LAT0, LON0)).lane_by_id()
    assert (lanes["201"].successors, lanes["202"].predecessors) == (["202"], ["201"])
    assert (lanes["202_inv"].successors, lanes["201_inv"].predecessors) == (["201_inv"], ["202_inv"])
    assert lanes["201_inv"].successors == [] and lanes["202"].successors == []


def _saved(m, tmp_path):
    out = str(tmp_path / "m.json")
    save_map(m, out)
    return out


def test_lanelet2_errors(tmp_path, capsys):
    with pytest.raises(Lanelet2ImportError, match="does not exist"):
        import_lanelet2(str(tmp_path / "missing.osm"))
    bad = tmp_path / "empty.osm"
    bad.write_text("<?xml version='1.0'?><osm version='0.6'><node id='-1' lat='49' lon='8'/></osm>")
    with pytest.raises(Lanelet2ImportError, match="no lanelets"):
        import_lanelet2(str(bad))
    garbage = tmp_path / "garbage.osm"
    garbage.write_text("<osm><node id='1'")
    with pytest.raises(Lanelet2ImportError, match="garbage.osm.*not readable as OSM XML"):
        import_lanelet2(str(garbage))
    assert import_main(["lanelet2", str(garbage), "--out", str(tmp_path / "out.json.gz")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("tgn import: error: Lanelet2 map") and str(garbage) in err and err.count("\n") == 1
    walkways = tmp_path / "walkways.osm"
    write_osm(walkways, with_light=False)
    walkways.write_text(walkways.read_text().replace("v='road'", "v='walkway'"))
    with pytest.raises(Lanelet2ImportError, match="no vehicle lanelets"):
        import_lanelet2(str(walkways), origin=(LAT0, LON0))
    with pytest.raises(Lanelet2CoordinatesError, match=r"lies in lat/lon \(14 of 14 points"):
        import_lanelet2(str(walkways), coordinates="local_tags")
    with pytest.raises(Lanelet2ImportError, match="coordinates must be one of"):
        import_lanelet2(str(walkways), coordinates="mgrs")


def test_tracks_to_bag_round_trip(osm, tmp_path):
    m = import_lanelet2(osm, origin=(LAT0, LON0))
    save_map(m, str(tmp_path / "map.json.gz"))
    csv = tmp_path / "tracks.csv"
    rows = straight_rows(1) + straight_rows(2, speed=0.0, n=30, x0=40.0) + straight_rows(3, 1.2, 40, 0.0, 0.0, "Pedestrian")
    write_tracks(csv, rows)
    bag = str(tmp_path / "rec.mcap")
    info = import_track_file(str(csv), m, "map.json.gz", bag, start_stamp_s=1e9, info={"split": "val"})
    assert info["tracks"] == 3 and info["warnings"] == [] and info["split"] == "val"
    rec = read_scenario(bag)
    assert rec.map_data.elements[0].id == 300
    st, xy = rec.tracks["1"]
    assert len(st) == 60 and abs(st[0] - 1e9) < 1e-6
    np.testing.assert_allclose(xy[-1], [5 + 8 * 5.9, 0], atol=1e-3)
    classes = {o.track_id: o.object_class for _, k, items in rec.events if k == "objects" for o in items
               if isinstance(o, ObjectObservation)}
    assert classes == {"1": "car", "2": "car", "3": "pedestrian"}
    # track 2 ends at frame 30: a DELETE in the next frame
    ends = [i.track_id for _, k, items in rec.events if k == "objects" for i in items if isinstance(i, TrackEnd)]
    assert "2" in ends


def test_plausibility_checks(tmp_path):
    csv = tmp_path / "deg.csv"
    rows = [(r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], math.degrees(0.5), r[9], r[10])
            for r in straight_rows(1, psi=0.5)]
    write_tracks(csv, rows)
    with pytest.raises(TrackCsvError, match="degrees"):
        check_tracks(read_tracks_csv(str(csv)))
    # psi small enough to pass the range test but in degrees: the motion check names the unit
    rows = [(r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], 5.0, r[9], r[10]) for r in straight_rows(1, psi=math.radians(5.0))]
    write_tracks(csv, rows)
    with pytest.raises(TrackCsvError, match="read as degrees they would agree"):
        check_tracks(read_tracks_csv(str(csv)))
    dup = tmp_path / "dup.csv"
    rows = straight_rows(1)
    write_tracks(dup, rows[:10] + [rows[9]] + rows[10:])
    tbl = read_tracks_csv(str(dup))
    assert len(tbl) == 60 and "repeat" in tbl.warnings[0]
    back = tmp_path / "back.csv"
    write_tracks(back, rows[:10] + [rows[5]] + rows[10:])
    with pytest.raises(TrackCsvError, match="not increasing"):
        read_tracks_csv(str(back))
    missing = tmp_path / "missing.csv"
    write_tracks(missing, rows[:3], header="track_id,timestamp_ms,x,y")
    with pytest.raises(TrackCsvError, match="missing column"):
        read_tracks_csv(str(missing))
    far = tmp_path / "far.csv"
    write_tracks(far, straight_rows(1, x0=5000.0))
    osm = tmp_path / "m.osm"
    write_osm(osm)
    warnings = check_tracks(read_tracks_csv(str(far)), import_lanelet2(str(osm), origin=(LAT0, LON0)))
    assert warnings and "outside the map" in warnings[0]


KML = """<?xml version="1.0" encoding="UTF-8"?>
<kml xmlns="http://www.opengis.net/kml/2.2"><Document>
{placemarks}
</Document></kml>"""
PM = """<Placemark><name>Lane {lane}</name><LineString><coordinates>{coords}</coordinates></LineString>
<ExtendedData><Data name="Source"><value>{lane}</value></Data><Data name="Sink"><value>{sinks}</value></Data>
<Data name="SignalGroup"><value>{groups}</value></Data></ExtendedData></Placemark>"""


def _coords(points):
    out = []
    for x, y in points:
        lat, lon = _ll(x, y)
        out.append(f"{lon:.10f},{lat:.10f},0")
    return " ".join(out)


def test_signal_phases_approaches_and_states(tmp_path):
    # two ingress lanes of one westward approach (stop line at x = 20) and one egress lane
    pms = [PM.format(lane=1, coords=_coords([(20, 0), (60, 0)]), sinks="3", groups="7"),
           PM.format(lane=2, coords=_coords([(20, 3.5), (60, 3.5)]), sinks="3", groups="8"),
           PM.format(lane=3, coords=_coords([(-20, 0), (-60, 0)]), sinks="", groups="")]
    kml = tmp_path / "lanes.kml"
    kml.write_text(KML.format(placemarks="\n".join(pms)))
    lanes = read_kml_lanes(str(kml), local_projector(LAT0, LON0))
    elements, groups = signal_elements(lanes, first_id=5)
    assert len(elements) == 1 and groups == {5: [7, 8]}
    e = elements[0]
    assert abs(abs(e.heading) - math.pi) < 0.05  # westbound
    np.testing.assert_allclose(e.control_regions[0].end, [-20, 0], atol=0.2)
    ph = tmp_path / "phases.csv"
    ph.write_text("signal_group_id,timestamp_ms,movement_state\n7,0,STOP_AND_REMAIN\n8,0,DARK\n"
                  "7,1000,PRE_MOVEMENT\n7,2000,PROTECTED_MOVEMENT_ALLOWED\n8,2000,PROTECTED_CLEARANCE\n")
    phases = read_signal_phases(str(ph))
    assert element_states(groups, phases, 500) == {5: LightState.RED}       # dark group ignored
    assert element_states(groups, phases, 1500) == {5: LightState.RED}      # red-amber is still red
    assert element_states(groups, phases, 2500) == {5: LightState.YELLOW}   # tie -> more restrictive
    assert approach_state([LightState.UNKNOWN]) == LightState.UNKNOWN
    bad = tmp_path / "bad.csv"
    bad.write_text("signal_group_id,timestamp_ms,movement_state\n1,0,PURPLE\n")
    with pytest.raises(ValueError, match="unknown movement state"):
        read_signal_phases(str(bad))


def test_signal_phases_leave_out_crossings_and_read_the_through_movement(tmp_path):
    # a westward approach: a through lane (group 7) and a left-turn lane with its own arrow
    # (group 8); a signalized crosswalk before it, drawn as two lanes that sink into each other
    pms = [PM.format(lane=1, coords=_coords([(20, 0), (60, 0)]), sinks="3", groups="7"),
           PM.format(lane=2, coords=_coords([(20, -3.5), (60, -3.5)]), sinks="4", groups="8"),
           PM.format(lane=3, coords=_coords([(-20, 0), (-60, 0)]), sinks="", groups=""),
           PM.format(lane=4, coords=_coords([(0, -20), (0, -60)]), sinks="", groups=""),
           PM.format(lane=10, coords=_coords([(15, -8), (15, 8)]), sinks="11", groups="20"),
           PM.format(lane=11, coords=_coords([(15, 8), (15, -8)]), sinks="10", groups="20")]
    kml = tmp_path / "lanes.kml"
    kml.write_text(KML.format(placemarks="\n".join(pms)))
    lanes = read_kml_lanes(str(kml), local_projector(LAT0, LON0))
    assert crossing_lanes(lanes) == [10, 11]
    by_id = {l.lane_id: l for l in lanes}
    assert abs(turn_deg(by_id[1], by_id[3])) < 2 and abs(turn_deg(by_id[2], by_id[4]) - 90) < 2  # left turn
    elements, groups = signal_elements(lanes, first_id=1)
    assert len(elements) == 1 and groups == {1: [7]}          # the crosswalk is no vehicle light
    assert "signal groups 7,8 (state: through groups 7)" in elements[0].source
    ph = tmp_path / "phases.csv"
    ph.write_text("signal_group_id,timestamp_ms,movement_state\n7,0,PROTECTED_MOVEMENT_ALLOWED\n"
                  "8,0,STOP_AND_REMAIN\n20,0,STOP_AND_REMAIN\n7,1000,STOP_AND_REMAIN\n8,1000,PROTECTED_MOVEMENT_ALLOWED\n")
    phases = read_signal_phases(str(ph))
    # through green, arrow red: GREEN (the majority over both groups would tie and read RED)
    assert element_states(groups, phases, 500) == {1: LightState.GREEN}
    assert element_states(groups, phases, 1500) == {1: LightState.RED}   # arrow green, through red


def test_cli_lanelet2_and_tracks(osm, tmp_path, capsys):
    out_map = str(tmp_path / "m.json.gz")
    assert import_main(["lanelet2", osm, "--out", out_map, "--origin", f"{LAT0},{LON0}"]) == 0
    assert len(load_map(out_map).lanes) == 2
    csv = tmp_path / "t.csv"
    write_tracks(csv, straight_rows(1))
    bag = str(tmp_path / "sub" / "t.mcap")
    assert import_main(["tracks", str(csv), "--map", out_map, "--out", bag, "--objects-type", "odometry"]) == 0
    rec = read_scenario(bag)
    assert os.path.samefile(rec.info["map_path"], out_map)
    bad = tmp_path / "bad.csv"
    write_tracks(bad, [(1, 0, 0, "Car", "nan", 0, 0, 0, 0, 4.5, 1.8)])
    assert import_main(["tracks", str(bad), "--map", out_map, "--out", str(tmp_path / "b.mcap")]) == 1
    assert "NaN" in capsys.readouterr().err
