"""Node outputs: ``tgn_ros.predictions.Predictions`` -> ROS messages (and trajectories back).

* ``encode_trajectories`` -> ``trajectory_msgs/MultiDOFJointTrajectory``: ``joint_names`` = actor
  ids; one point per future step k with ``time_from_start = (k+1) * dt``; ``transforms[a]`` =
  predicted position (z = 0) + heading quaternion, ``velocities[a].linear`` = predicted velocity
  (map frame); ``accelerations`` empty.  Heading: ``tgn_ros.geometry.motion_headings`` of the
  predicted velocities with ``min_heading_speed`` (slower steps keep the previous heading; slow
  steps before the first fast one take ``initial_yaw``, per actor, e.g. the current yaw).
* ``encode_interactions`` / ``encode_light_states`` / ``encode_diagnostics`` ->
  ``diagnostic_msgs/DiagnosticArray`` (``DiagnosticStatus.level`` is a one-byte ``bytes``); an
  edge published GOING / YIELDING also carries its label's confidence (key ``confidence``).
* ``encode_markers`` -> ``visualization_msgs/MarkerArray`` for RViz: DELETEALL first, then a
  LINE_STRIP per actor path (a namespace and colour per source of the paths: the model's, the
  map-based predictor's; the most likely path of each actor, and in ``<prefix>/other_paths`` the
  others of an actor with several: ``other_paths``, thinner, opacity from the confidence:
  ``tgn_ros.predictions.path_alpha``), an ARROW per non-IGNORING edge (GOING green, YIELDING red, its alpha
  from the label's confidence: ``tgn_ros.interactions.label_display``), a TEXT per light with its
  inferred state.
"""
from __future__ import annotations

from typing import Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Pose, Transform, Twist, Vector3
from rclpy.serialization import serialize_message
from std_msgs.msg import ColorRGBA, Header
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint
from visualization_msgs.msg import Marker, MarkerArray

from tgn_ros.geometry import motion_headings
from tgn_ros.interactions.label_display import CONFIDENCE_KEY, arrow_alpha, published_confidences
from tgn_ros.predictions import MAP_BASED, MODEL, Predictions, path_alpha
from tgn_ros.types import INTERACTION_NAMES, LIGHT_CLASS_NAMES, Interaction, LightState

from .lights import LIGHT_COLOURS
from .stamps import from_time, quaternion_to_yaw, to_duration, to_time, yaw_to_quaternion

LEVEL_OK, LEVEL_WARN, LEVEL_ERROR, LEVEL_STALE = 0, 1, 2, 3
HARDWARE_ID = "tgn_ros"
ELEMENT_PREFIX = "element:"


def serialize(msg) -> bytes:
    """CDR bytes of a message object (``rclpy.serialization.serialize_message``), for the core
    modules that must not import rclpy (benchmarks comparing with ``msg_adapters.cdr``)."""
    return serialize_message(msg)


def _header(stamp: float, frame_id: str) -> Header:
    return Header(stamp=to_time(stamp), frame_id=frame_id)


def level_bytes(level: int) -> bytes:
    """DiagnosticStatus level (0 OK, 1 WARN, 2 ERROR, 3 STALE) as the one-byte ``bytes`` rclpy wants."""
    level = int(level)
    if level not in (LEVEL_OK, LEVEL_WARN, LEVEL_ERROR, LEVEL_STALE):
        raise ValueError(f"diagnostic level must be 0..3 (OK, WARN, ERROR, STALE), got {level}")
    return bytes([level])


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.6g}"
    return str(v)


def _prob(p: float) -> str:
    return f"{float(p):.4f}"


# ------------------------------------------------------------------------------ trajectories

def trajectory_arrays(pred: Predictions) -> Tuple[np.ndarray, np.ndarray, int, int]:
    """``(positions, velocities, A, T)`` of ``pred`` as float64 ``(A, T, 2)`` arrays; ValueError
    when they do not match the actor ids."""
    pos = np.asarray(pred.positions, dtype=np.float64)
    vel = np.asarray(pred.velocities, dtype=np.float64)
    A = len(pred.actor_ids)
    T = pos.shape[1] if pos.ndim == 3 else 0
    if pos.shape != (A, T, 2) or vel.shape != (A, T, 2):
        raise ValueError(f"Predictions positions {pos.shape} / velocities {vel.shape} do not match "
                         f"{A} actor ids and (A, T, 2)")
    return pos, vel, A, T


def encode_trajectories(pred: Predictions, min_heading_speed: float = 0.5,
                        initial_yaw: Optional[Sequence[float]] = None) -> MultiDOFJointTrajectory:
    """Predictions -> MultiDOFJointTrajectory (see module doc). ``positions``: (A, T, 2)."""
    pos, vel, A, T = trajectory_arrays(pred)
    yaw = motion_headings(vel, min_heading_speed, initial_yaw)
    msg = MultiDOFJointTrajectory()
    msg.header = _header(pred.stamp, pred.frame_id)
    msg.joint_names = [str(i) for i in pred.actor_ids]
    if A == 0:
        return msg
    for k in range(T):
        pt = MultiDOFJointTrajectoryPoint()
        pt.time_from_start = to_duration((k + 1) * pred.dt)
        pt.transforms = [Transform(translation=Vector3(x=float(pos[a, k, 0]), y=float(pos[a, k, 1]), z=0.0),
                                   rotation=yaw_to_quaternion(yaw[a, k])) for a in range(A)]
        pt.velocities = [Twist(linear=Vector3(x=float(vel[a, k, 0]), y=float(vel[a, k, 1]), z=0.0))
                         for a in range(A)]
        msg.points.append(pt)
    return msg


def decode_trajectories(msg: MultiDOFJointTrajectory) -> Tuple[List[str], np.ndarray, float]:
    """MultiDOFJointTrajectory -> ``(ids, positions (A, T, 2), stamp)``; for tests and metrics.

    Raises ``ValueError`` when a point does not have one transform per joint.
    """
    ids = list(msg.joint_names)
    A, T = len(ids), len(msg.points)
    pos = np.zeros((A, T, 2))
    for k, pt in enumerate(msg.points):
        if len(pt.transforms) != A:
            raise ValueError(f"trajectory point {k} has {len(pt.transforms)} transforms for {A} joint names")
        for a, tf in enumerate(pt.transforms):
            pos[a, k] = (tf.translation.x, tf.translation.y)
    return ids, pos, from_time(msg.header.stamp)


def decode_trajectory_headings(msg: MultiDOFJointTrajectory) -> np.ndarray:
    """``(A, T)`` yaw of each transform (companion of ``decode_trajectories``)."""
    A, T = len(msg.joint_names), len(msg.points)
    out = np.zeros((A, T))
    for k, pt in enumerate(msg.points):
        for a, tf in enumerate(pt.transforms[:A]):
            out[a, k] = quaternion_to_yaw(tf.rotation)
    return out


# ------------------------------------------------------------------------------ diagnostics

def _status(name: str, level: int, message: str, values: Mapping[str, object]) -> DiagnosticStatus:
    return DiagnosticStatus(level=level_bytes(level), name=name, message=message, hardware_id=HARDWARE_ID,
                            values=[KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()])


def encode_interactions(pred: Predictions) -> DiagnosticArray:
    """One DiagnosticStatus per edge: name ``"src->dst"``, message = label, values = the three
    probabilities (keys ``INTERACTION_NAMES``), then on an edge published GOING / YIELDING its
    label's confidence (key ``CONFIDENCE_KEY``: ``tgn_ros.interactions.label_display``)."""
    out = DiagnosticArray(header=_header(pred.stamp, pred.frame_id))
    probs = np.asarray(pred.edge_probs, dtype=np.float64).reshape(-1, 3)
    labels = pred.edge_labels
    confidences = published_confidences(pred.edge_scores)
    for e, (src, dst) in enumerate(zip(pred.edge_src, pred.edge_dst)):
        st = _status(f"{src}->{dst}", LEVEL_OK, INTERACTION_NAMES[int(labels[e])], {})
        st.values = [KeyValue(key=n, value=_prob(p)) for n, p in zip(INTERACTION_NAMES, probs[e])]
        if e in confidences:
            st.values.append(KeyValue(key=CONFIDENCE_KEY, value=confidences[e]))
        out.status.append(st)
    return out


def encode_light_states(pred: Predictions) -> DiagnosticArray:
    """One status per light: ``light:<id>``, message = inferred state, values = probabilities,
    ``input`` state and ``inferred`` (``true`` when the input was UNKNOWN and the model decided)."""
    out = DiagnosticArray(header=_header(pred.stamp, pred.frame_id))
    probs = np.asarray(pred.light_probs, dtype=np.float64).reshape(-1, 3)
    for lid, p, inp, state, inferred in zip(pred.light_ids, probs, pred.light_input,
                                            pred.light_states, pred.light_inferred):
        st = _status(f"light:{lid}", LEVEL_OK, LightState(state).name, {})
        st.values = [KeyValue(key=n, value=_prob(v)) for n, v in zip(LIGHT_CLASS_NAMES, p)]
        st.values.append(KeyValue(key="input", value=LightState(inp).name))
        st.values.append(KeyValue(key="inferred", value="true" if inferred else "false"))
        out.status.append(st)
    return out


def encode_diagnostics(name: str, level: int, message: str, values: Mapping[str, object],
                       stamp: float, hardware_id: str = HARDWARE_ID) -> DiagnosticArray:
    """One-status DiagnosticArray (for ``/diagnostics``); values are formatted (floats ``%.6g``)."""
    st = _status(name, level, message, values)
    st.hardware_id = hardware_id
    return DiagnosticArray(header=_header(stamp, ""), status=[st])


# ------------------------------------------------------------------------------ RViz markers

# RGB of the predicted paths and of the GOING / YIELDING interaction arrows
# per source of the paths (``Predictions.sources``): the marker namespace (after the prefix) and RGB
MARKER_PATH_NAMESPACES = {MODEL: "paths", MAP_BASED: "map_based_paths"}
MARKER_PATH_COLOURS = {MODEL: (0.2, 0.5, 1.0), MAP_BASED: (1.0, 0.55, 0.1)}
MARKER_EDGE_COLOURS = {Interaction.GOING: (0.0, 0.9, 0.0), Interaction.YIELDING: (1.0, 0.0, 0.0)}
MARKER_OTHER_PATHS = "other_paths"  # namespace of the paths after an actor's most likely one


def other_paths(pred: Predictions) -> List[Tuple[int, np.ndarray, float]]:
    """(actor row, path (T, 2), opacity ``path_alpha`` of its confidence) of every path after the
    first (most likely) of each actor with several (``Predictions.paths_of``: a K-mode model's
    modes, a map-based object's paths), finite paths only, in actor then path order."""
    out: List[Tuple[int, np.ndarray, float]] = []
    for a in range(len(pred.actor_ids)):
        if pred.actor_ids[a] not in pred.path_sets and pred.mode_positions is None:
            continue
        paths, conf = pred.paths_of(a)
        if len(conf) < 2:
            continue
        rest = np.asarray(paths[1:], np.float64)
        c = np.asarray(conf[1:], np.float64)
        ok = np.isfinite(rest).all(axis=(1, 2)) & np.isfinite(c)
        alpha = path_alpha(c).tolist()
        out.extend((a, rest[k], alpha[k]) for k in np.flatnonzero(ok).tolist())
    return out


def encode_markers(pred: Predictions, ns_prefix: str = "tgn",
                   element_positions: Optional[Mapping[int, Tuple[float, float]]] = None,
                   actor_positions: Optional[Mapping[str, Tuple[float, float]]] = None) -> MarkerArray:
    """Predictions -> RViz MarkerArray.

    Namespaces ``<prefix>/paths`` (LINE_STRIP per actor whose paths are the model's, id = actor
    index), ``<prefix>/map_based_paths`` (the same for the map-based predictor's actors, their
    most likely path; ``MARKER_PATH_NAMESPACES``), ``<prefix>/interactions``
    (ARROW src -> dst per GOING/YIELDING edge, id = edge index, alpha ``arrow_alpha`` of the
    label's confidence), ``<prefix>/lights`` (TEXT per
    light, id = light id).  Arrow ends and light texts need node positions: actors use
    ``actor_positions[id]`` (current position) when given, else their first predicted position;
    ``element:<id>`` nodes and lights use ``element_positions[id]`` (from the map).  Edges or
    lights without a known position are left out.
    """
    header = _header(pred.stamp, pred.frame_id)
    out = MarkerArray()
    out.markers.append(Marker(header=header, ns="", id=0, action=Marker.DELETEALL))
    pos = np.asarray(pred.positions, dtype=np.float64)
    elements = {int(k): v for k, v in (element_positions or {}).items()}
    node_xy: Dict[str, Tuple[float, float]] = {}
    for a, aid in enumerate(pred.actor_ids):
        if actor_positions and aid in actor_positions:
            node_xy[str(aid)] = tuple(map(float, actor_positions[aid]))
        elif pos.shape[1]:
            node_xy[str(aid)] = (float(pos[a, 0, 0]), float(pos[a, 0, 1]))
        pts = ([Point(x=node_xy[str(aid)][0], y=node_xy[str(aid)][1], z=0.2)]
               if actor_positions and aid in actor_positions else [])
        pts += [Point(x=float(x), y=float(y), z=0.2) for x, y in pos[a]]
        source = pred.source_of(a)
        r, g, b = MARKER_PATH_COLOURS[source]
        out.markers.append(Marker(header=header, ns=f"{ns_prefix}/{MARKER_PATH_NAMESPACES[source]}", id=a,
                                  type=Marker.LINE_STRIP,
                                  action=Marker.ADD, pose=Pose(), scale=Vector3(x=0.3, y=0.0, z=0.0),
                                  color=ColorRGBA(r=r, g=g, b=b, a=0.9), points=pts, text=str(aid)))
    for m, (a, path, alpha) in enumerate(other_paths(pred)):
        aid = pred.actor_ids[a]
        pts = ([Point(x=node_xy[str(aid)][0], y=node_xy[str(aid)][1], z=0.2)]
               if actor_positions and aid in actor_positions else [])
        pts += [Point(x=float(x), y=float(y), z=0.2) for x, y in path]
        r, g, b = MARKER_PATH_COLOURS[pred.source_of(a)]
        out.markers.append(Marker(header=header, ns=f"{ns_prefix}/{MARKER_OTHER_PATHS}", id=m, type=Marker.LINE_STRIP,
                                  action=Marker.ADD, pose=Pose(), scale=Vector3(x=0.15, y=0.0, z=0.0),
                                  color=ColorRGBA(r=r, g=g, b=b, a=alpha), points=pts, text=str(aid)))
    for lid, (x, y) in elements.items():
        node_xy[f"{ELEMENT_PREFIX}{lid}"] = (float(x), float(y))
    scored = pred.edge_scores
    labels, alphas = scored.labels, arrow_alpha(scored.confidence)
    for e, (src, dst) in enumerate(zip(pred.edge_src, pred.edge_dst)):
        label = Interaction(int(labels[e]))
        if label == Interaction.IGNORING or src not in node_xy or dst not in node_xy:
            continue
        (x0, y0), (x1, y1) = node_xy[src], node_xy[dst]
        r, g, b = MARKER_EDGE_COLOURS[label]
        out.markers.append(Marker(header=header, ns=f"{ns_prefix}/interactions", id=e, type=Marker.ARROW,
                                  action=Marker.ADD, pose=Pose(), scale=Vector3(x=0.2, y=0.6, z=0.6),
                                  color=ColorRGBA(r=r, g=g, b=b, a=float(alphas[e])),
                                  points=[Point(x=x0, y=y0, z=0.5), Point(x=x1, y=y1, z=0.5)],
                                  text=f"{src}->{dst} {label.name}"))
    for lid, state, inferred in zip(pred.light_ids, pred.light_states, pred.light_inferred):
        if int(lid) not in elements:
            continue
        x, y = elements[int(lid)]
        r, g, b = LIGHT_COLOURS[LightState(state)]
        text = LightState(state).name + ("?" if inferred else "")
        out.markers.append(Marker(header=header, ns=f"{ns_prefix}/lights", id=int(lid),
                                  type=Marker.TEXT_VIEW_FACING, action=Marker.ADD,
                                  pose=Pose(position=Point(x=float(x), y=float(y), z=3.0)),
                                  scale=Vector3(x=0.0, y=0.0, z=1.5), color=ColorRGBA(r=r, g=g, b=b, a=1.0),
                                  text=text))
    return out
