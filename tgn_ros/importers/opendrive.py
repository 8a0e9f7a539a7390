"""OpenDRIVE (``.xodr``) -> tgn map, through SUMO's ``netconvert`` and ``tgn_ros.sumo.convert_map``.

``import_opendrive(xodr_path, out_map_path)`` runs ``netconvert --opendrive-files`` (the binary of
the ``eclipse-sumo`` wheel) into a temporary SUMO net with the options the project's own networks
use (junction-internal lanes on, no turnarounds, static signal plans) and no offset
normalisation, so the map keeps the OpenDRIVE inertial frame (metres; ``geoReference`` is not
applied).  The SUMO net converter then builds lanes, turn regions and traffic elements exactly as
for simulated networks (``tgn_ros.sumo.convert_map``: traffic lights where the OpenDRIVE signals
made netconvert build a signalized junction, stop / yield signs from the junction's right of way),
and the map is saved with ``map_format.save_map`` (gzip when the name ends with ``.gz``).

The lane graph, crosswalks and walkways come from the SUMO net as for simulated networks
(connections through the junction-internal lanes; crossings where netconvert builds them).
``driving_side``: right where the roads have ``rule="RHT"``, inferred from the lanes where no road
has a rule (``map_format.infer_driving_side``).  Roads with ``rule="LHT"`` are refused
(``OpenDriveImportError``): netconvert builds every OpenDRIVE road as right-hand traffic (the
lanes right of the reference line along it, the left ones against it), so the lanes of a
left-hand road would run the wrong way.

Element ids are 1, 2, ... in the converter's order, not OpenDRIVE signal ids.  Files with text
before the ``<?xml`` declaration (some exports put a comment first, which netconvert rejects) are
converted from a copy without it.
"""
from __future__ import annotations

import os
import re
import tempfile
from typing import Optional

from ..scene.map_format import MapData, infer_driving_side, save_map
from ..sumo import SumoError, run_sumo, sumo_binary
from ..sumo.convert_map import NetConversionError, convert_net

NETCONVERT_OPENDRIVE_OPTIONS = ("--no-turnarounds", "true", "--no-internal-links", "false",
                                "--offset.disable-normalization", "true", "--tls.default-type", "static",
                                "--junctions.corner-detail", "5")


class OpenDriveImportError(ValueError):
    """The OpenDRIVE file cannot be imported; the message names the file and the cause."""


def _netconvert_input(xodr_path: str, tmp: str) -> str:
    """``xodr_path``, or a copy without what precedes the XML declaration when something does."""
    with open(xodr_path, "rb") as f:
        data = f.read()
    if b"<OpenDRIVE" not in data:
        raise OpenDriveImportError(f"OpenDRIVE file {xodr_path!r}: no <OpenDRIVE> element")
    start = data.find(b"<?xml")
    if start <= 0 or not data[:start].strip():
        return xodr_path
    copy = os.path.join(tmp, os.path.basename(xodr_path))
    with open(copy, "wb") as f:
        f.write(data[start:])
    return copy


def traffic_rule(xodr_path: str) -> Optional[str]:
    """"right" when the file's ``<road>`` elements have ``rule="RHT"``, None when no road has a
    rule; ``OpenDriveImportError`` when any road has ``rule="LHT"`` (module docstring)."""
    with open(xodr_path, "rb") as f:
        text = f.read().decode("utf-8", errors="replace")
    rules = re.findall(r"<road\b[^>]*\brule\s*=\s*[\"'](\w+)[\"']", text)
    lht = sum(r.upper() == "LHT" for r in rules)
    if lht:
        raise OpenDriveImportError(f"OpenDRIVE file {xodr_path!r}: {lht} road(s) with rule=\"LHT\": left-hand "
                                   "traffic is not supported (netconvert would build its lanes in the "
                                   "right-hand directions, every lane running the wrong way)")
    return "right" if any(r.upper() == "RHT" for r in rules) else None


def import_opendrive(xodr_path: str, out_map_path: str, name: Optional[str] = None) -> MapData:
    """Convert ``xodr_path`` and write the tgn map to ``out_map_path``; returns the map.

    ``name``: map name (default: the file name without its extensions).  Raises
    ``OpenDriveImportError`` for a missing or unreadable file, a netconvert failure or a map
    without lanes.
    """
    if not os.path.isfile(xodr_path):
        raise OpenDriveImportError(f"OpenDRIVE file {xodr_path!r}: does not exist")
    name = name or os.path.basename(xodr_path).split(".")[0]
    rule = traffic_rule(xodr_path)
    with tempfile.TemporaryDirectory(prefix="tgn_opendrive_") as tmp:
        src = _netconvert_input(xodr_path, tmp)
        net = os.path.join(tmp, f"{name}.net.xml")
        try:
            run_sumo([sumo_binary("netconvert"), "--opendrive-files", src, "--output-file", net,
                      *NETCONVERT_OPENDRIVE_OPTIONS], f"netconvert {os.path.basename(xodr_path)}")
            converted = convert_net(net, name=name)
        except (SumoError, NetConversionError) as exc:
            raise OpenDriveImportError(f"OpenDRIVE file {xodr_path!r}: {exc}") from None
    m = converted.map
    if not m.lanes:
        raise OpenDriveImportError(f"OpenDRIVE file {xodr_path!r}: netconvert found no lanes")
    m.source_path = os.path.abspath(xodr_path)
    m.driving_side = rule or infer_driving_side(m.lanes)
    save_map(m, out_map_path)
    return m
