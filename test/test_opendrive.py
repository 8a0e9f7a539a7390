"""tgn_ros.importers.opendrive: an OpenDRIVE file that netconvert writes from the tiny SUMO fixture
(three junctions, one signalized) imports back into a tgn map with its lanes and traffic lights."""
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
    lht = tmp_path / "lht.xodr"
    lht.write_text(re.sub(r"<road ", '<road rule="LHT" ', text))
    assert import_opendrive(str(lht), str(tmp_path / "lh.json")).driving_side == "left"
