"""Plain, ROS-free core types shared by the whole pipeline.

Conventions (used everywhere in the project):

* All positions are metres in one fixed map frame (``frame_id`` of the map, default ``map``).
* ``yaw`` / heading is the angle of the heading vector from the map x-axis, radians, CCW.
* A *node frame* has its origin at the node and its **y-axis along the node heading**; its
  x-axis therefore points to the node's right.  ``tgn_ros.geometry`` holds the transforms.
* Stamps are float seconds (ROS time converted by ``msg_adapters``).
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence

import numpy as np


class LightState(enum.IntEnum):
    """Traffic-light state as observed in the input and as predicted by the light head.

    The light head predicts the first three (``NUM_LIGHT_CLASSES``); UNKNOWN is input only.
    """

    RED = 0
    YELLOW = 1
    GREEN = 2
    UNKNOWN = 3

    @classmethod
    def parse(cls, text: str) -> "LightState":
        """Case-insensitive parse of ``RED``/``YELLOW``/``GREEN``/``UNKNOWN``; raises ValueError."""
        key = str(text).strip().upper()
        if key not in cls.__members__:
            raise ValueError(f"unknown traffic-light state {text!r}; expected RED, YELLOW, GREEN or UNKNOWN")
        return cls[key]


NUM_LIGHT_CLASSES = 3
LIGHT_CLASS_NAMES = ("RED", "YELLOW", "GREEN")


class ElementKind(str, enum.Enum):
    """Kinds of static traffic element stored in the map."""

    TRAFFIC_LIGHT = "traffic_light"
    STOP_SIGN = "stop_sign"
    YIELD_SIGN = "yield_sign"


class NodeType(enum.IntEnum):
    """The 7 node types of the hybrid graph (index into the one-hot, paper 3.1)."""

    VEHICLE = 0
    STOP_SIGN = 1
    YIELD_SIGN = 2
    RED_LIGHT = 3
    GREEN_LIGHT = 4
    YELLOW_LIGHT = 5
    UNKNOWN_LIGHT = 6


NUM_NODE_TYPES = 7
NODE_TYPE_NAMES = tuple(t.name for t in NodeType)

_LIGHT_NODE_TYPE = {
    LightState.RED: NodeType.RED_LIGHT,
    LightState.GREEN: NodeType.GREEN_LIGHT,
    LightState.YELLOW: NodeType.YELLOW_LIGHT,
    LightState.UNKNOWN: NodeType.UNKNOWN_LIGHT,
}


def element_node_type(kind: ElementKind, light_state: LightState = LightState.UNKNOWN) -> NodeType:
    """Node type of a traffic element; a light's type follows its current state."""
    if kind == ElementKind.STOP_SIGN:
        return NodeType.STOP_SIGN
    if kind == ElementKind.YIELD_SIGN:
        return NodeType.YIELD_SIGN
    return _LIGHT_NODE_TYPE[LightState(light_state)]


class Interaction(enum.IntEnum):
    """Interaction label of a directed edge (i -> j), paper 3.2."""

    IGNORING = 0
    GOING = 1
    YIELDING = 2


NUM_INTERACTIONS = 3
INTERACTION_NAMES = tuple(i.name for i in Interaction)


@dataclass(frozen=True)
class ObjectObservation:
    """One tracked object at one stamp, in the fixed frame.

    ``vx``/``vy`` are map-frame velocity (m/s) when the tracker gives it, else None.
    ``parked`` is an optional flag from the input (None = not given).
    """

    track_id: str
    object_class: str
    stamp: float
    x: float
    y: float
    yaw: float
    length: float = 4.5
    width: float = 1.8
    vx: Optional[float] = None
    vy: Optional[float] = None
    frame_id: str = "map"
    parked: Optional[bool] = None


@dataclass(frozen=True)
class TrackEnd:
    """The input says a track ended (marker DELETE); ``track_id`` None means all (DELETEALL), or,
    with ``object_class`` set, all tracks of that class (a DELETEALL restricted to a namespace).
    ``object_class`` is ignored when ``track_id`` is set."""

    track_id: Optional[str]
    stamp: float
    object_class: Optional[str] = None


@dataclass(frozen=True)
class LightObservation:
    """State of one map traffic light (element id) at one stamp."""

    light_id: int
    state: LightState
    stamp: float


@dataclass
class ActorHistories:
    """Actors of one scene with their history on the 2 Hz grid ending at ``stamp``.

    Arrays are in the map frame; A = number of actors, T = history length (5).

    * ``track_ids``: list of A track ids
    * ``object_classes``: list of A class names
    * ``positions``: (A, T, 2) float64, last index is the current state
    * ``velocities``: (A, T, 2) float64
    * ``mask``: (A, T) bool, True where the state was observed (else padded)
    * ``yaw``: (A,) float64 current heading
    * ``sizes``: (A, 2) float64 (length, width)
    """

    stamp: float
    track_ids: List[str]
    object_classes: List[str]
    positions: np.ndarray
    velocities: np.ndarray
    mask: np.ndarray
    yaw: np.ndarray
    sizes: np.ndarray

    def __len__(self) -> int:
        return len(self.track_ids)

    @classmethod
    def empty(cls, stamp: float, history: int = 5) -> "ActorHistories":
        return cls(stamp, [], [], np.zeros((0, history, 2)), np.zeros((0, history, 2)),
                   np.zeros((0, history), bool), np.zeros((0,)), np.zeros((0, 2)))

    def select(self, idx: Sequence[int]) -> "ActorHistories":
        idx = np.asarray(idx, dtype=np.int64)
        return ActorHistories(self.stamp, [self.track_ids[i] for i in idx],
                              [self.object_classes[i] for i in idx], self.positions[idx],
                              self.velocities[idx], self.mask[idx], self.yaw[idx], self.sizes[idx])


@dataclass
class SceneSnapshot:
    """Everything the graph builder needs for one scene at one stamp (map passed separately).

    ``light_states`` maps map light id -> state seen in the input (lights absent or stale are
    UNKNOWN; the builder treats missing keys as UNKNOWN).  ``ego_id`` is the track id of the
    self-driving vehicle if known (the 300 m filter centres on it; None or absent = no distance
    filter, and the actor centroid only decides who survives the ``max_actors`` cap).
    """

    stamp: float
    actors: ActorHistories
    light_states: Dict[int, LightState] = field(default_factory=dict)
    ego_id: Optional[str] = None
