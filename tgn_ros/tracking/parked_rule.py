"""Which tracks are parked vehicles (left out of the scene): a pure array function.

A track is parked if its newest observation carries ``parked=True``, or if it is *stationary*
and farther than ``spec.parked_lane_distance`` from every vehicle lane centreline
(``VehicleLaneIndex``; without a lane index only the flag applies).  Stationary: every stored
observation of the last ``spec.parked_min_history`` seconds (before the newest one) lies within
``spec.parked_speed * spec.parked_min_history`` of the newest position -- i.e. its mean speed
over that span is below ``parked_speed`` -- and the observations cover that span (the track has
been stationary for at least ``parked_min_history - match_tolerance`` seconds of observations).
Input velocities are not used for this test (tracker velocities of standing objects are noisy).
``parked=False`` in the input does not override the rule.  Only tracks with a current state
can be parked.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from ..config import HistorySpec
from ..scene.lane_index import VehicleLaneIndex


def parked_mask(parked_flags: np.ndarray, stamps: np.ndarray, positions: np.ndarray,
                first: np.ndarray, current_positions: np.ndarray, current: np.ndarray,
                spec: HistorySpec, match_tolerance: float,
                lane_index: Optional[VehicleLaneIndex]) -> np.ndarray:
    """(A,) bool, True for the parked tracks (module docstring).

    ``parked_flags`` (A,): the newest input flag; stored observations ``stamps`` (A, m) and
    ``positions`` (A, m, 2), right-aligned with each track's oldest entry at ``first`` (A,);
    ``current_positions`` (A, 2) and ``current`` (A,) bool: the state at the current grid time
    and whether it is observed; ``match_tolerance`` (s).
    """
    ts, pos = stamps, positions
    parked = parked_flags & current
    if lane_index is None or spec.parked_min_history <= 0:
        return parked
    s_new = ts[:, -1]
    m = ts.shape[1]
    valid = np.arange(m)[None, :] >= first[:, None]
    in_win = valid & (ts >= (s_new - spec.parked_min_history)[:, None])
    newest = pos[:, -1]
    dist = np.hypot(*(pos - newest[:, None, :]).transpose(2, 0, 1))
    radius = spec.parked_speed * spec.parked_min_history
    bad = valid & (dist > radius)
    # the track must not have moved within the window and the observations must cover it
    moved = (bad & in_win).any(axis=1)
    # earliest observation of the span: the latest one at or before the window start
    before = valid & (ts <= (s_new - spec.parked_min_history + match_tolerance)[:, None])
    covered = before.any(axis=1)
    k_start = np.where(covered, m - 1 - np.argmax(before[:, ::-1], axis=1), 0)
    start_bad = bad[np.arange(len(ts)), k_start]
    stationary = current & covered & ~moved & ~start_bad & ~parked
    if stationary.any():
        cand = np.flatnonzero(stationary)
        d = lane_index.distance(current_positions[cand])
        off = d > spec.parked_lane_distance
        parked[cand[off]] = True
    return parked
