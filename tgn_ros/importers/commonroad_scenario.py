"""Reading a CommonRoad scenario XML (format 2020a, ``commonroad-io``): its dynamic obstacles as
tracks (``obstacle_table``) and its light states per time step (``light_states``).

Light states, per frame at time step k (``TrafficLight.get_state_at_time_step``; the same states on
the input and the ground-truth light topics): green -> GREEN, yellow -> YELLOW, red and red_yellow
-> RED (red_yellow is the end of red; the node has no state for it), inactive -> UNKNOWN; an
inactive light, or one without a cycle, is UNKNOWN in every frame.

Dynamic obstacles -> tracks (track id = the obstacle id), one sample per time step of the initial
state and the trajectory:

* class: car, truck, bus, motorcycle, bicycle, pedestrian as ``tracks_csv.CLASS_NAMES``; taxi,
  priority vehicle and parked vehicle -> car; any other type keeps its lower-case name (no
  graph actor);
* pose: position = the centre of the shape (CommonRoad's state position, shifted by the
  rectangle's ``origin_x_shift`` when it has one), yaw = orientation;
* velocity (map frame, carried in the bag with ``objects_type`` ``odometry``): CommonRoad gives the
  speed along the heading, so vx, vy = v cos(yaw), v sin(yaw); point-mass states (``PMState``)
  give vx, vy directly and the yaw is their direction;
* size: rectangle length / width, circle 2 r, polygon extents along / across the heading;
* stamps: 1e9 s + time_step * dt (the scenario's ``timeStepSize``, 0.1 s for NGSIM).
Static obstacles are not tracks (a warning counts them).

A non-finite or missing position / orientation is a ``CommonRoadImportError`` naming the file,
the obstacle and the time step.
"""
from __future__ import annotations

import contextlib
import logging
import math
import os
from typing import Dict, Iterator, List, Mapping, Optional, Sequence, Tuple

import numpy as np
from commonroad.common.file_reader import CommonRoadFileReader
from commonroad.scenario.state import PMState
from commonroad.scenario.traffic_light import TrafficLightState

from ..types import LightState
from .signal_phases import approach_state
from .tracks_csv import TrackTable, class_name

LIGHT_STATES = {TrafficLightState.GREEN: LightState.GREEN, TrafficLightState.YELLOW: LightState.YELLOW,
                TrafficLightState.RED: LightState.RED, TrafficLightState.RED_YELLOW: LightState.RED,
                TrafficLightState.INACTIVE: LightState.UNKNOWN}
VEHICLE_ALIASES = {"taxi": "car", "priorityvehicle": "car", "parkedvehicle": "car"}


class CommonRoadImportError(ValueError):
    """A CommonRoad scenario cannot be read or converted; the message names the file and the cause."""


@contextlib.contextmanager
def _quiet_commonroad() -> Iterator[None]:
    """commonroad-io logs a warning per 2020a intersection successor it renames; keep them out."""
    log = logging.getLogger("commonroad")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)


def read_scenario_xml(path: str):
    """``(Scenario, PlanningProblemSet)`` of a 2020a XML file; raises ``CommonRoadImportError``."""
    if not os.path.isfile(path):
        raise CommonRoadImportError(f"CommonRoad scenario {path!r}: does not exist or is not a file")
    try:
        with _quiet_commonroad():
            scenario, problems = CommonRoadFileReader(path).open()
    except Exception as exc:  # commonroad-io raises lxml, KeyError, ValueError, AssertionError, ...
        raise CommonRoadImportError(f"CommonRoad scenario {path!r}: not readable: "
                                    f"{type(exc).__name__}: {exc}") from None
    return scenario, problems



def _shape_size(shape) -> Optional[Tuple[float, float, float]]:
    """(length, width, origin x shift) of an obstacle shape, None when it has no usable size."""
    if hasattr(shape, "length") and hasattr(shape, "width"):
        return float(shape.length), float(shape.width), float(getattr(shape, "origin_x_shift", 0.0) or 0.0)
    if hasattr(shape, "radius"):
        return 2.0 * float(shape.radius), 2.0 * float(shape.radius), 0.0
    if hasattr(shape, "vertices"):
        v = np.asarray(shape.vertices, float).reshape(-1, 2)
        if len(v):
            ext = v.max(axis=0) - v.min(axis=0)
            return float(ext[0]), float(ext[1]), 0.0
    return None


def _state_sample(path: str, oid: int, st) -> Tuple[float, float, float, Optional[float], Optional[float]]:
    """(x, y, yaw, vx, vy) of one state (shape-origin position); raises ``CommonRoadImportError``."""
    where = f"CommonRoad scenario {path!r}: obstacle {oid} at time step {st.time_step}"
    try:
        pos = np.asarray(st.position, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise CommonRoadImportError(f"{where}: position is not an exact point ({type(st.position).__name__})") from None
    if pos.shape[0] < 2 or not np.all(np.isfinite(pos[:2])):
        raise CommonRoadImportError(f"{where}: position missing or not finite")
    if isinstance(st, PMState):
        vx, vy = st.velocity, st.velocity_y
        if vx is None or vy is None:
            raise CommonRoadImportError(f"{where}: point-mass state without velocity")
        vx, vy = float(vx), float(vy)
        yaw = math.atan2(vy, vx)
    else:
        yaw = getattr(st, "orientation", None)
        if yaw is None or not isinstance(yaw, (int, float, np.floating)) or not math.isfinite(float(yaw)):
            raise CommonRoadImportError(f"{where}: orientation missing, not exact or not finite")
        yaw = float(yaw)
        v = getattr(st, "velocity", None)
        if isinstance(v, (int, float, np.floating)) and math.isfinite(float(v)):
            vx, vy = float(v) * math.cos(yaw), float(v) * math.sin(yaw)
        else:
            vx = vy = None
    if vx is not None and not (math.isfinite(vx) and math.isfinite(vy)):
        raise CommonRoadImportError(f"{where}: velocity not finite")
    return float(pos[0]), float(pos[1]), yaw, vx, vy


def obstacle_table(path: str, scenario) -> Tuple[TrackTable, List[str]]:
    """The dynamic obstacles as a ``TrackTable`` (t_ms = time_step * dt) and the warnings."""
    dt = float(scenario.dt)
    rows = []
    warnings: List[str] = []
    no_velocity = 0
    for obs in sorted(scenario.dynamic_obstacles, key=lambda o: o.obstacle_id):
        oid = int(obs.obstacle_id)
        size = _shape_size(obs.obstacle_shape)
        if size is None or not all(math.isfinite(s) for s in size) or size[0] <= 0 or size[1] <= 0:
            raise CommonRoadImportError(f"CommonRoad scenario {path!r}: obstacle {oid}: shape "
                                        f"{type(obs.obstacle_shape).__name__} has no usable length / width")
        length, width, shift = size
        cls = class_name(obs.obstacle_type.value)
        cls = VEHICLE_ALIASES.get(cls, cls)
        states = [obs.initial_state]
        traj = getattr(obs.prediction, "trajectory", None) if obs.prediction is not None else None
        if traj is not None:
            states += [s for s in traj.state_list if s.time_step > obs.initial_state.time_step]
        for st in states:
            x, y, yaw, vx, vy = _state_sample(path, oid, st)
            if shift:  # the state is at the shape's origin; the centre lies -shift along the heading
                x, y = x - shift * math.cos(yaw), y - shift * math.sin(yaw)
            no_velocity += vx is None
            rows.append((oid, int(round(int(st.time_step) * dt * 1000.0)), cls, x, y, yaw, length, width,
                         0.0 if vx is None else vx, 0.0 if vy is None else vy))
    if not rows:
        raise CommonRoadImportError(f"CommonRoad scenario {path!r}: no dynamic obstacles")
    if scenario.static_obstacles:
        warnings.append(f"{path}: {len(scenario.static_obstacles)} static obstacle(s) are not written as tracks")
    rows.sort(key=lambda r: (r[0], r[1]))
    num = np.array([r[3:] for r in rows], np.float64)
    has_v = no_velocity == 0
    if not has_v:
        warnings.append(f"{path}: {no_velocity} state(s) without a velocity: no tracker velocity in the bag")
    tbl = TrackTable(path, np.array([r[0] for r in rows], np.int64), np.array([r[1] for r in rows], np.int64),
                     [r[2] for r in rows], num[:, 0], num[:, 1], num[:, 2], num[:, 3], num[:, 4],
                     num[:, 5] if has_v else None, num[:, 6] if has_v else None,
                     source="CommonRoad scenario", heading_name="orientation")
    return tbl, warnings


def light_state(tl, time_step: int) -> LightState:
    """State of one CommonRoad traffic light at ``time_step`` (module docstring)."""
    cycle = tl.traffic_light_cycle
    if not tl.active or cycle is None or not cycle.cycle_elements or not cycle.active:
        return LightState.UNKNOWN
    return LIGHT_STATES.get(cycle.get_state_at_time_step(int(time_step)), LightState.UNKNOWN)


def light_states(scenario, state_of: Mapping[int, Sequence[int]], time_step: int) -> Dict[int, LightState]:
    """State of each light element at ``time_step``: ``state_of`` element id -> the CommonRoad
    light ids it is read from (``commonroad_map.convert_map``), combined by
    ``signal_phases.approach_state`` (majority of the known states, ties to the more restrictive)."""
    by_id = {int(t.traffic_light_id): t for t in scenario.lanelet_network.traffic_lights}
    return {eid: approach_state([light_state(by_id[i], time_step) for i in ids]) for eid, ids in state_of.items()}

