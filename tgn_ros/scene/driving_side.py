"""Left-hand traffic seen as right-hand traffic: the mirror ``y -> -y`` of a scene and its outputs.

The shipped model was trained on right-hand traffic only.  On a map whose traffic keeps to the
left (``MapData.driving_side``, or the node parameter ``driving_side``) the ``Predictor``
(``tgn_ros.predictor``) builds the graph of the MIRRORED scene -- the mirrored map (rasters,
traffic elements) and the mirrored actor histories (``ScenePipeline(mirror=True)``) -- so the
model sees right-hand traffic, and mirrors its outputs back: every ``Predictions`` is in the real
map frame.  Ids, node order, edges, light ids and light states are not touched.

The mirror ``M`` about the map frame's x-axis: a point or vector ``(x, y) -> (x, -y)``, a heading
``yaw -> -yaw``.  It is its own inverse (plain negation, exact in floating point: mirroring twice
gives back the same numbers) and an isometry (distances, speeds, who reaches a crossing first do
not change) that reverses the sense of turning, so a road where traffic keeps to the left becomes
one where it keeps to the right.  On a map (``mirror_map``) every point is mirrored and what is
defined by the side swaps: a lane's left and right boundaries, their marker flags and its left /
right neighbours (the left of the direction of travel becomes its right), the turn labels of
junction lanes and turn regions (``left`` <-> ``right``), the driving side.  Lane order, ids and
the lane graph's successors / predecessors stay.

``resolve_driving_side`` chooses the side a Predictor treats a map as (auto = the map's).
"""
from __future__ import annotations

import dataclasses
from typing import Tuple

import numpy as np

from ..types import ActorHistories, SceneSnapshot
from .map_format import DRIVING_SIDES, ControlRegion, Lane, MapData, TrafficElement, TurnRegion, Walkway

#: the side of the road the model's training traffic kept to
MODEL_DRIVING_SIDE = "right"
#: what the ``driving_side`` node parameter accepts: auto (the map's) or a side
DRIVING_SIDE_CHOICES = ("auto",) + DRIVING_SIDES
_SWAP = {"left": "right", "right": "left"}


def mirror_points(a: np.ndarray) -> np.ndarray:
    """Points or vectors ``(..., 2)`` -> a float64 copy ``(..., 2)`` with y negated."""
    out = np.array(a, dtype=np.float64)
    out[..., 1] = -out[..., 1]
    return out


def mirror_poses(p: np.ndarray) -> np.ndarray:
    """Poses ``(..., 3)`` (x, y, yaw) -> a float64 copy ``(..., 3)`` (x, -y, -yaw)."""
    out = np.array(p, dtype=np.float64)
    out[..., 1:3] = -out[..., 1:3]
    return out


def _lane(l: Lane) -> Lane:
    """The mirrored lane: left and right (boundaries, marker flags, neighbours, turn) swapped."""
    return dataclasses.replace(
        l, centerline=mirror_points(l.centerline), left_boundary=mirror_points(l.right_boundary),
        right_boundary=mirror_points(l.left_boundary), left_is_marker=l.right_is_marker,
        right_is_marker=l.left_is_marker, turn=_SWAP.get(l.turn, l.turn), successors=list(l.successors),
        predecessors=list(l.predecessors), left=l.right, right=l.left)


def _element(e: TrafficElement) -> TrafficElement:
    regions = [ControlRegion(mirror_points(c.start), mirror_points(c.end)) for c in e.control_regions]
    return dataclasses.replace(e, position=mirror_points(e.position), control_regions=regions)


def mirror_map(m: MapData) -> MapData:
    """The mirror image of a map (module docstring), its driving side the other one; ``m`` is not
    changed.  ``mirror_map(mirror_map(m))`` holds the same numbers as ``m``."""
    return dataclasses.replace(
        m, lanes=[_lane(l) for l in m.lanes],
        turn_regions=[TurnRegion(_SWAP.get(r.turn, r.turn), mirror_points(r.polygon)) for r in m.turn_regions],
        elements=[_element(e) for e in m.elements],
        crosswalks=[dataclasses.replace(c, centerline=mirror_points(c.centerline), polygon=mirror_points(c.polygon))
                    for c in m.crosswalks],
        walkways=[Walkway(w.id, mirror_points(w.polygon)) for w in m.walkways],
        projection=dict(m.projection), driving_side=_SWAP.get(m.driving_side, m.driving_side))


def mirror_actors(a: ActorHistories) -> ActorHistories:
    """Actor histories with positions ``(A, T, 2)`` and velocities ``(A, T, 2)`` mirrored and the
    current yaw ``(A,)`` negated; ids, classes, masks and sizes kept."""
    return dataclasses.replace(a, positions=mirror_points(a.positions), velocities=mirror_points(a.velocities),
                               yaw=-np.asarray(a.yaw, np.float64), track_ids=list(a.track_ids),
                               object_classes=list(a.object_classes))


def mirror_snapshot(s: SceneSnapshot) -> SceneSnapshot:
    """A scene snapshot with mirrored actors (``mirror_actors``); light states and ego id kept."""
    return dataclasses.replace(s, actors=mirror_actors(s.actors), light_states=dict(s.light_states))


def resolve_driving_side(requested: str, m: MapData) -> Tuple[str, bool, str]:
    """The side a Predictor treats map ``m`` as: ``(side, mirror, why)``.

    ``requested``: ``auto`` (the map's ``driving_side``) or ``right`` / ``left`` (overrides the
    map's).  ``mirror``: the side differs from the model's (``MODEL_DRIVING_SIDE``), so the model
    sees the mirrored scene.  ``why``: one line for the node's start-up log.  ValueError for any
    other ``requested``.
    """
    req = str(requested)
    if req not in DRIVING_SIDE_CHOICES:
        raise ValueError(f"driving_side must be one of {list(DRIVING_SIDE_CHOICES)}, got {requested!r}")
    map_side = m.driving_side
    if req == "auto":
        side = map_side
        source = "the map's" + (" (inferred from its lanes)" if m.lane_graph == "inferred" else "")
    else:
        side = req
        source = ("parameter driving_side" + (f", overriding the map's {map_side}" if map_side != side
                                              else ", the map's too"))
    mirror = side != MODEL_DRIVING_SIDE
    how = ("the model sees the scene mirrored (y -> -y) and its outputs are mirrored back" if mirror
           else "the model sees the scene as it is")
    return side, mirror, f"{side}, {source}: {how}"

