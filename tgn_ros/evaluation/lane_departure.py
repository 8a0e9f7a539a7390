"""Whether a path ends off the road: the distance of its last point to the nearest vehicle lane.

``end_lane_distances`` gives, for every sample of a ``SampleSet`` and every model (and the true
path, ``TRUE_PATH``), the distance (m) of the position at the last horizon step to the nearest
vehicle-lane centreline of its recording's map (``tgn_ros.scene.lane_index.VehicleLaneIndex``;
``inf`` beyond the index's exact range).  ``off_lane`` marks the ones farther than
``OFF_LANE_DISTANCE`` (2 m: about half a lane, so a point between two lanes of one road is on the
road and a point beside the outer lane is not).
"""
from __future__ import annotations

from typing import Dict, Mapping

import numpy as np

from ..scene.lane_index import VehicleLaneIndex
from .samples import SampleSet

OFF_LANE_DISTANCE = 2.0
TRUE_PATH = "true path"


def end_lane_distances(s: SampleSet, indices: Mapping[str, VehicleLaneIndex]) -> Dict[str, np.ndarray]:
    """{model | ``TRUE_PATH``: (S,) distance (m) of the last step to the nearest vehicle
    centreline}; ``indices``: recording name (``SampleSet.recording``) -> its map's index; rows of
    a recording without one are NaN."""
    ends = {name: pred[:, -1] for name, pred in s.pred.items()}
    ends[TRUE_PATH] = s.gt[:, -1] if len(s) else np.zeros((0, 2))
    out = {name: np.full(len(s), np.nan) for name in ends}
    rec = np.asarray(s.recording, dtype=object)
    for name_rec in set(s.recording):
        index = indices.get(name_rec)
        if index is None:
            continue
        rows = np.flatnonzero(rec == name_rec)
        for name, end in ends.items():
            out[name][rows] = index.distance(np.asarray(end[rows], np.float64))
    return out


def off_lane(distances: Mapping[str, np.ndarray]) -> Dict[str, np.ndarray]:
    """{name: (S,) bool} the last step lies farther than ``OFF_LANE_DISTANCE`` from every vehicle
    centreline (``inf`` counts; NaN, an unknown map or point, does not)."""
    return {name: np.asarray(d, np.float64) > OFF_LANE_DISTANCE for name, d in distances.items()}
