"""Predictions -> Foxglove ``SceneUpdate`` (protobuf, ``foxglove-sdk``) for Foxglove / Lichtblick's 3D panel,
whose 3D panel draws no ``MultiDOFJointTrajectory``; RViz keeps ``~/output/markers``.

``scene_update(pred, element_positions, actor_boxes)`` -> one ``foxglove.messages.SceneUpdate``:
a deletion of every earlier entity, then entities stamped ``pred.stamp`` in ``pred.frame_id``:

* ``actor/<id>``: for every object with paths (``Predictions.every_object``: the model's actors
  and the map-based objects) its predicted paths as line strips (current position, then the T
  predicted positions; the model's in blue, the map-based predictor's in orange, the most likely
  thick, the others thin, each path's opacity from its confidence: ``predictions.path_alpha``;
  a K-mode model's actors have K paths), a box at the current pose (``actor_boxes``: id -> (x, y, yaw, length,
  width); else none, and the paths start at the first predicted position), the id as text and
  metadata ``source`` (``model`` / ``map_based``), ``class`` and ``confidences``;
* ``edge/<src>-><dst>``: an arrow from the source to the destination node for GOING (green) and
  YIELDING (red) edges whose two ends have a position (actors: current, else first predicted;
  ``element:<id>``: ``element_positions``), its alpha from the label's confidence
  (``tgn_ros.interactions.label_display``, the rule of the RViz markers), metadata ``label`` and,
  where the label has a finite confidence, ``confidence`` (the pair margin, ``%.4f``: the value
  of ``~/output/interactions``); IGNORING edges (abstained ones included) have no arrow;
* ``light/<id>``: a sphere at the light coloured by its inferred state and the state name as text
  (``?`` appended when the model inferred it).

``SceneWriter(path)`` writes such updates to an MCAP file (``mcap`` writer, one channel with the
SDK's protobuf schema), a file of its own beside the rosbag2 bag (whose channels are all CDR).
Non-finite positions are left out (a path with any is not drawn).
"""
from __future__ import annotations

import math
from typing import Dict, Mapping, Optional, Tuple

import numpy as np
from foxglove.messages import (ArrowPrimitive, Color, CubePrimitive, KeyValuePair, LinePrimitive,
                               LinePrimitiveLineType, Point3, Pose, Quaternion, SceneEntity, SceneEntityDeletion,
                               SceneEntityDeletionType, SceneUpdate, SpherePrimitive, TextPrimitive, Timestamp,
                               Vector3)
from mcap.writer import CompressionType, Writer

from ..interactions.label_display import CONFIDENCE_KEY, arrow_alpha, published_confidences
from ..predictions import MAP_BASED, MODEL, Predictions, path_alpha
from ..types import Interaction, LightState

TOPIC = "/tgn_node/scene"
ELEMENT_PREFIX = "element:"
_PATHS = {MODEL: (0.2, 0.5, 1.0), MAP_BASED: (1.0, 0.55, 0.1)}  # line colour per source of the paths
_BOX = (0.2, 0.4, 1.0)
_EDGES = {Interaction.GOING: (0.0, 0.9, 0.0), Interaction.YIELDING: (1.0, 0.0, 0.0)}
_LIGHTS = {LightState.RED: (1.0, 0.0, 0.0), LightState.YELLOW: (1.0, 0.85, 0.0),
           LightState.GREEN: (0.0, 0.9, 0.0), LightState.UNKNOWN: (0.6, 0.6, 0.6)}
_HEIGHT = 1.5

Box = Tuple[float, float, float, float, float]  # x, y, yaw, length, width


def _color(rgb, a: float = 0.9) -> Color:
    return Color(r=rgb[0], g=rgb[1], b=rgb[2], a=a)


def _pose(x: float, y: float, z: float = 0.0, yaw: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=float(x), y=float(y), z=float(z)),
                orientation=Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw)))


def _finite(*v: float) -> bool:
    return all(math.isfinite(float(x)) for x in v)


def scene_update(pred: Predictions, element_positions: Optional[Mapping[int, Tuple[float, float]]] = None,
                 actor_boxes: Optional[Mapping[str, Box]] = None) -> SceneUpdate:
    """One cycle's predictions as a ``SceneUpdate`` (module doc). ``pred.positions``: (A, T, 2)."""
    sec = math.floor(pred.stamp)
    stamp = Timestamp(sec=int(sec), nsec=min(999_999_999, int(round((pred.stamp - sec) * 1e9))))
    frame = str(pred.frame_id)
    pred = pred.every_object()
    boxes = dict(actor_boxes or {})
    elements = {int(k): (float(v[0]), float(v[1])) for k, v in (element_positions or {}).items()}
    node_xy: Dict[str, Tuple[float, float]] = {}
    entities = []
    for a, aid in enumerate(pred.actor_ids):
        aid = str(aid)
        box = boxes.get(aid)
        if box is not None and not _finite(*box):
            box = None
        paths, conf = pred.paths_of(a)
        ok = [k for k in range(len(paths)) if len(paths[k]) and np.isfinite(paths[k]).all()]
        if box is not None:
            node_xy[aid] = (float(box[0]), float(box[1]))
        elif ok:
            node_xy[aid] = (float(paths[ok[0]][0, 0]), float(paths[ok[0]][0, 1]))
        source = pred.source_of(a)
        lines, cubes, texts = [], [], []
        for rank, k in enumerate(ok):
            pts = ([Point3(x=node_xy[aid][0], y=node_xy[aid][1], z=0.2)] if box is not None else [])
            pts += [Point3(x=float(x), y=float(y), z=0.2) for x, y in paths[k]]
            lines.append(LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=_pose(0.0, 0.0),
                                       thickness=0.3 if rank == 0 else 0.15, scale_invariant=False, points=pts,
                                       color=_color(_PATHS[source], float(path_alpha(conf[k])))))
        if box is not None:
            x, y, yaw, length, width = (float(v) for v in box)
            cubes.append(CubePrimitive(pose=_pose(x, y, 0.5 * _HEIGHT, yaw),
                                       size=Vector3(x=length, y=width, z=_HEIGHT), color=_color(_BOX, 0.6)))
        if aid in node_xy:
            texts.append(TextPrimitive(pose=_pose(node_xy[aid][0], node_xy[aid][1], _HEIGHT + 1.0), billboard=True,
                                       font_size=14.0, scale_invariant=True, color=_color((1.0, 1.0, 1.0), 1.0),
                                       text=aid))
        meta = [KeyValuePair(key="source", value=source),
                KeyValuePair(key="class", value=(pred.classes[a] if pred.classes else "") or "unknown"),
                KeyValuePair(key="confidences", value=",".join(f"{float(conf[k]):.3f}" for k in ok))]
        entities.append(SceneEntity(timestamp=stamp, frame_id=frame, id=f"actor/{aid}", lines=lines, cubes=cubes,
                                    texts=texts, metadata=meta))
    for lid, (x, y) in elements.items():
        node_xy[f"{ELEMENT_PREFIX}{lid}"] = (x, y)
    scored = pred.edge_scores
    alphas = arrow_alpha(scored.confidence)
    confidences = published_confidences(scored)
    for e, (src, dst) in enumerate(zip(pred.edge_src, pred.edge_dst)):
        label = Interaction(int(scored.labels[e]))
        if label == Interaction.IGNORING or src not in node_xy or dst not in node_xy:
            continue
        (x0, y0), (x1, y1) = node_xy[src], node_xy[dst]
        length = math.hypot(x1 - x0, y1 - y0)
        if length < 1e-6:
            continue
        head = min(1.5, 0.3 * length)
        arrow = ArrowPrimitive(pose=_pose(x0, y0, 0.5, math.atan2(y1 - y0, x1 - x0)), shaft_length=length - head,
                               shaft_diameter=0.2, head_length=head, head_diameter=0.6,
                               color=_color(_EDGES[label], float(alphas[e])))
        meta = [KeyValuePair(key="label", value=label.name)]
        if e in confidences:
            meta.append(KeyValuePair(key=CONFIDENCE_KEY, value=confidences[e]))
        entities.append(SceneEntity(timestamp=stamp, frame_id=frame, id=f"edge/{src}->{dst}", arrows=[arrow],
                                    metadata=meta))
    for lid, state, inferred in zip(pred.light_ids, pred.light_states, pred.light_inferred):
        if int(lid) not in elements:
            continue
        x, y = elements[int(lid)]
        state = LightState(state)
        entities.append(SceneEntity(
            timestamp=stamp, frame_id=frame, id=f"light/{int(lid)}",
            spheres=[SpherePrimitive(pose=_pose(x, y, 3.0), size=Vector3(x=1.0, y=1.0, z=1.0),
                                     color=_color(_LIGHTS[state], 1.0))],
            texts=[TextPrimitive(pose=_pose(x, y, 4.2), billboard=True, font_size=14.0, scale_invariant=True,
                                 color=_color(_LIGHTS[state], 1.0), text=state.name + ("?" if inferred else ""))]))
    deletion = SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.All)
    return SceneUpdate(deletions=[deletion], entities=entities)


class SceneWriter:
    """``SceneUpdate`` messages into an MCAP file (protobuf channel ``topic``); use as a context manager."""

    def __init__(self, path: str, topic: str = TOPIC) -> None:
        self._fh = open(path, "wb")
        self._mcap = Writer(self._fh, compression=CompressionType.ZSTD)
        self._mcap.start(profile="", library="tgn_ros")
        schema = SceneUpdate.get_schema()
        sid = self._mcap.register_schema(name=schema.name, encoding=schema.encoding, data=bytes(schema.data))
        self._channel = self._mcap.register_channel(topic=topic, message_encoding="protobuf", schema_id=sid)
        self._seq = 0
        self.count = 0

    def write(self, update: SceneUpdate, log_time_ns: int) -> None:
        data = update.encode()
        self._mcap.add_message(channel_id=self._channel, log_time=int(log_time_ns), publish_time=int(log_time_ns),
                               data=data, sequence=self._seq)
        self._seq += 1
        self.count += 1

    def close(self) -> None:
        if self._fh is not None:
            try:
                self._mcap.finish()
            finally:
                self._fh.close()
                self._fh = None

    def __enter__(self) -> "SceneWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
