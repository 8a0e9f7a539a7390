"""SUMO traffic simulation -> tgn_ros data (maps and MCAP bags).

* ``networks``    named, seeded road networks built with SUMO's netgenerate/netconvert
* ``demand``      seeded randomTrips demand at several densities, two+ vehicle classes
* ``convert_map`` SUMO ``.net.xml`` -> ``tgn_ros.scene.map_format.MapData``
* ``scenario``    the scenario spec, the in-memory recording, seeded occlusion and ego
* ``record``      run a scenario with libsumo at 10 Hz and write an MCAP bag
* ``recording_bag`` a recording -> MCAP bag, map file and info side file

This module only locates the SUMO installation (the ``eclipse-sumo`` wheel) and runs its tools.
"""
from __future__ import annotations

import os
import subprocess
import sys
from typing import List, Sequence


class SumoError(RuntimeError):
    """A SUMO tool failed or SUMO is not installed; the message names the tool and its stderr."""


def sumo_home() -> str:
    """SUMO_HOME of the installed ``eclipse-sumo`` wheel (falls back to ``$SUMO_HOME``)."""
    try:
        import sumo  # the eclipse-sumo wheel, optional: without it $SUMO_HOME is used

        home = sumo.SUMO_HOME
    except ImportError:
        home = os.environ.get("SUMO_HOME", "")
    if not home or not os.path.isdir(home):
        raise SumoError("SUMO not found: install eclipse-sumo (requirements.txt) or set SUMO_HOME")
    return str(home)


def sumo_env() -> dict:
    """Environment for SUMO subprocesses (SUMO_HOME set so XML validation is not disabled noisily)."""
    env = dict(os.environ)
    env["SUMO_HOME"] = sumo_home()
    return env


def sumo_binary(name: str) -> str:
    """Path of a SUMO binary (``netgenerate``, ``netconvert``, ``duarouter``, ``sumo``)."""
    path = os.path.join(sumo_home(), "bin", name)
    if not os.path.isfile(path):
        raise SumoError(f"SUMO binary {name!r} not found at {path}")
    return path


def sumo_tool(name: str) -> str:
    """Path of a SUMO python tool script (e.g. ``randomTrips.py``)."""
    path = os.path.join(sumo_home(), "tools", name)
    if not os.path.isfile(path):
        raise SumoError(f"SUMO tool {name!r} not found at {path}")
    return path


def run_sumo(cmd: Sequence[str], what: str, cwd: str | None = None) -> str:
    """Run a SUMO tool; returns stdout, raises ``SumoError`` with the tail of stderr on failure."""
    try:
        res = subprocess.run(list(cmd), cwd=cwd, env=sumo_env(), capture_output=True, text=True,
                             timeout=600)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise SumoError(f"{what}: could not run {cmd[0]}: {exc}") from None
    if res.returncode != 0:
        tail = "\n".join((res.stderr or res.stdout).strip().splitlines()[-15:])
        raise SumoError(f"{what}: {os.path.basename(cmd[0])} exited {res.returncode}:\n{tail}")
    return res.stdout


def python_tool_cmd(name: str, args: Sequence[str]) -> List[str]:
    """Command line running a SUMO python tool with this interpreter."""
    return [sys.executable, sumo_tool(name), *args]
