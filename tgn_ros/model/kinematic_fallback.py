"""Kinematic fallback: constant velocity for actors whose learned prediction is not to be trusted.

Applied to the model's node-frame output (``traj`` (N, T, 4)) by every consumer of model outputs
-- the ``Predictor`` (node, replay, real-traffic evaluation) and ``tgn evaluate`` -- through
``apply_fallback``.  An actor falls back (``FallbackSpec``) when

* ``implausible``: its predicted path gets farther from the current position than a vehicle can
  go, |p_k| > |v0| t_k + a t_k^2 / 2 + ``margin`` at some step k, with v0 the current velocity
  estimate of the input and a = ``max_accel`` (m/s^2; 0 = no check): a rollout that left the
  training distribution (a standing car sent off at full throttle).  A new track without an
  input velocity has v0 = 0 (the history cannot estimate it yet), so its envelope is that of a
  standing car: real trackers start many tracks on standing cars, and with a tracker velocity in
  the input (Odometry, Autoware) and the node's ``use_input_velocity`` v0 is known from the first
  observation; and when it turns harder than a vehicle at its speed can, v |d psi / dt| >
  ``max_lateral_accel`` (m/s^2; 0 = no check) at some step, with psi the heading of the path's
  step velocities (p_k - p_{k-1}) / dt (the current velocity first) and v the lower speed of the
  two steps, counted only above ``TURN_CHECK_SPEED``: a full turn at a junction at 12 m/s where
  real drivers go straight (``lateral_accel``);
* ``off_map``: its map raster has no vehicle motion path (channel ``VEHICLE_PATHS``): the map does
  not cover where it drives, so the map-based prediction has nothing to go on;
* ``standing``: it stands (current speed estimate below ``standing_speed``, m/s; 0 = no check;
  observed one step before too, so the speed is measured) and no traffic element is among its graph neighbours (no edge to or from an element node):
  nothing in the inputs says when it will go, and the model's guess of a start is worse than
  standing on real traffic (the default and its validation figures: ``results/real/README.md``).
  A standing actor with a light, stop or yield sign in its graph keeps the model's prediction.

The fallback is constant velocity in the actor's node frame: p_k = v0 t_k, v_k = v0.  Elements are
never changed.

Several modes (a K-mode model: ``apply_mode_fallback`` on (N, K, T, 4) futures, most likely
first, and their (N, K) probabilities): the checks read each mode on its own.  An actor falls
back when its most likely mode fails, or when at least ``mode_votes`` of its modes fail (node
parameter ``mode_fallback_votes``; 1: any failing mode, 0: the most likely alone decides); the
failing modes of an actor that does not fall back are dropped (probability 0, the others
renormalised, order kept).  Modes that fail the checks mark a scene the model is unsure of.

An actor that falls back has one future: every mode is replaced by the constant-velocity path,
with probability 1 on the first and 0 on the others (the consumers of the modes drop the modes of
probability 0: ``Predictions.paths_of``).  A single mode (K = 1)
is the single-path case exactly.  ``Predictions.fallback`` names the reason per actor ("" when the model's
prediction is used), and the node counts them in ``/diagnostics``.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import List, Optional, Tuple

import numpy as np

from ..geometry import wrap_angle

VEHICLE_PATHS = 6  # index of "vehicle_motion_paths" in config.MAP_CHANNELS
TURN_CHECK_SPEED = 2.0  # m/s: steps slower than this carry no heading to check (``lateral_accel``)
REASONS = ("", "implausible", "off_map", "standing")


@dataclass(frozen=True)
class FallbackSpec:
    max_accel: float = 2.0      # m/s^2 envelope of a plausible path; 0 = no plausibility check
    max_lateral_accel: float = 2.0  # m/s^2: a path turning harder than this is implausible; 0 = no check
    margin: float = 1.0         # m added to the envelope
    off_map: bool = False       # constant velocity where the raster shows no vehicle lane
    standing_speed: float = 0.3  # m/s: standing actors without an element neighbour keep standing; 0 = off
    mode_votes: int = 2         # K modes: this many failing modes send the actor to the fallback (0 = only the most likely)

    @property
    def active(self) -> bool:
        return self.max_accel > 0 or self.max_lateral_accel > 0 or self.off_map or self.standing_speed > 0


def element_neighbours(edge_index: np.ndarray, is_actor: np.ndarray) -> np.ndarray:
    """(N,) bool: the node has an edge to or from an element node (``~is_actor``); edge_index (2, E)."""
    is_actor = np.asarray(is_actor, bool)
    out = np.zeros(is_actor.shape[0], bool)
    ei = np.asarray(edge_index, np.int64).reshape(2, -1)
    if ei.shape[1]:
        src, dst = ei
        out[src[~is_actor[dst]]] = True
        out[dst[~is_actor[src]]] = True
    return out


def lateral_accel(paths: np.ndarray, v0: np.ndarray, dt: float) -> np.ndarray:
    """(N, K) the largest lateral acceleration v |d psi / dt| (m/s^2) along each of K node-frame
    paths (N, K, T, >=2) positions from the current one at the origin, v0 (N, 2) the current
    velocity (module docstring: ``max_lateral_accel``); steps below ``TURN_CHECK_SPEED`` count 0,
    a non-finite one inf."""
    n, k, horizon = paths.shape[:3]
    pos = np.concatenate([np.zeros((n, k, 1, 2)), np.asarray(paths[..., :2], np.float64)], axis=2)
    vel = np.concatenate([np.broadcast_to(np.asarray(v0, np.float64)[:, None, None, :], (n, k, 1, 2)),
                          np.diff(pos, axis=2) / dt], axis=2)  # (N, K, T + 1, 2)
    speed = np.hypot(vel[..., 0], vel[..., 1])
    turn = np.abs(wrap_angle(np.diff(np.arctan2(vel[..., 1], vel[..., 0]), axis=2)))
    slow = np.minimum(speed[..., 1:], speed[..., :-1])
    with np.errstate(invalid="ignore"):
        acc = np.where(slow > TURN_CHECK_SPEED, slow * turn / dt, 0.0)
    acc[~(np.isfinite(slow) & np.isfinite(turn))] = np.inf  # a non-finite path is never plausible
    return acc.max(axis=2) if horizon else np.zeros((n, k))


def fallback_reasons(traj: np.ndarray, past_states: np.ndarray, rasters: np.ndarray, is_actor: np.ndarray,
                     dt: float, spec: FallbackSpec, edge_index: Optional[np.ndarray] = None) -> np.ndarray:
    """(N,) index into ``REASONS`` per node: traj (N, T, 4) (or (N, K, T, 4): every mode checked),
    past_states (N, H, 6), rasters
    (N, C, H', W') uint8, is_actor (N,) bool, edge_index (2, E) of the model's graph (needed by the
    ``standing`` check; ValueError without it when the check is on)."""
    n, horizon = traj.shape[0], traj.shape[-2]
    reason = np.zeros(n, np.int64)
    if n == 0 or not spec.active:
        return reason
    actor = np.asarray(is_actor, bool)
    paths = np.asarray(traj).reshape(n, -1, horizon, traj.shape[-1])  # (N, K, T, 4), K = 1 for (N, T, 4)
    speed = np.hypot(past_states[:, -1, 2], past_states[:, -1, 3])  # current speed estimate (N,)
    if spec.standing_speed > 0:
        if edge_index is None:
            raise ValueError("the standing fallback needs the graph's edge_index")
        seen_before = past_states[:, -2, 4] > 0  # observed dt ago too: the speed is measured, not unknown
        reason[actor & seen_before & (speed < spec.standing_speed) & ~element_neighbours(edge_index, actor)] = 3
    if spec.off_map and rasters.shape[1] > VEHICLE_PATHS:
        empty = ~(np.asarray(rasters[:, VEHICLE_PATHS]) > 0).reshape(n, -1).any(axis=1)
        reason[actor & empty] = 2
    if spec.max_accel > 0:
        v0 = speed.astype(np.float64)
        t = dt * np.arange(1, horizon + 1)
        reach = v0[:, None] * t[None, :] + 0.5 * spec.max_accel * t[None, :] ** 2 + spec.margin
        dist = np.hypot(paths[:, :, :, 0], paths[:, :, :, 1])
        bad = actor & ((dist > reach[:, None, :]).any(axis=(1, 2)) | ~np.isfinite(paths).all(axis=(1, 2, 3))) \
            & (reason == 0)
        reason[bad] = 1
    if spec.max_lateral_accel > 0:
        turns = (lateral_accel(paths, past_states[:, -1, 2:4], dt) > spec.max_lateral_accel).any(axis=1)
        reason[actor & turns & (reason == 0)] = 1
    return reason


def constant_velocity_traj(past_states: np.ndarray, horizon: int, dt: float) -> np.ndarray:
    """(N, T, 4) node-frame constant velocity from the current velocity of ``past_states``."""
    v0 = past_states[:, -1, 2:4].astype(np.float64)
    t = dt * np.arange(1, horizon + 1)
    pos = v0[:, None, :] * t[None, :, None]
    return np.concatenate([pos, np.broadcast_to(v0[:, None, :], pos.shape)], axis=2)


def apply_fallback(traj: np.ndarray, past_states: np.ndarray, rasters: np.ndarray, is_actor: np.ndarray,
                   dt: float, spec: FallbackSpec, edge_index: Optional[np.ndarray] = None
                   ) -> Tuple[np.ndarray, np.ndarray]:
    """(traj with fallback rows replaced (N, T, 4), reason index per node (N,)); ``edge_index``
    (2, E): the model's graph (``fallback_reasons``)."""
    traj = np.asarray(traj)
    reason = fallback_reasons(traj, past_states, rasters, is_actor, dt, spec, edge_index)
    if not reason.any():
        return traj, reason
    out = np.array(traj, dtype=np.float64, copy=True)
    rows = np.flatnonzero(reason)
    out[rows] = constant_velocity_traj(past_states[rows], traj.shape[1], dt)
    return out.astype(traj.dtype), reason


def apply_mode_fallback(mode_traj: np.ndarray, mode_probs: np.ndarray, past_states: np.ndarray,
                        rasters: np.ndarray, is_actor: np.ndarray, dt: float, spec: FallbackSpec,
                        edge_index: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``apply_fallback`` on K modes (module docstring): mode_traj (N, K, T, 4) most likely first,
    mode_probs (N, K) -> (mode_traj with every mode of a fallback actor the constant-velocity path,
    mode_probs with (1, 0, ..., 0) for those actors, reason (N,)).  An actor falls back when its
    most likely mode fails a check or at least ``spec.mode_votes`` (> 0) of its modes do
    (reason ``implausible``); the failing modes of the others are dropped (probability 0,
    constant-velocity path, the rest renormalised and kept in order)."""
    mode_traj = np.asarray(mode_traj)
    n, k = mode_traj.shape[:2]
    if k > 1:
        # per actor: the standing and off-map checks; per mode: the path checks (rows i K + m)
        reason = fallback_reasons(mode_traj[:, :1], past_states, rasters, is_actor, dt,
                                  replace(spec, max_accel=0.0, max_lateral_accel=0.0), edge_index)
        paths_only = replace(spec, off_map=False, standing_speed=0.0)
        each = fallback_reasons(mode_traj.reshape(n * k, 1, *mode_traj.shape[2:]), np.repeat(past_states, k, axis=0),
                                rasters[:0], np.repeat(is_actor, k), dt, paths_only).reshape(n, k)
        reason[(reason == 0) & (each[:, 0] != 0)] = 1
        each[reason != 0] = 0
        if spec.mode_votes > 0:
            reason[(reason == 0) & ((each != 0).sum(axis=1) >= spec.mode_votes)] = 1
        drop = (each != 0) & (reason == 0)[:, None]
    else:
        reason = fallback_reasons(mode_traj, past_states, rasters, is_actor, dt, spec, edge_index)
        drop = np.zeros(mode_traj.shape[:2], bool)
    if not reason.any() and not drop.any():
        return mode_traj, mode_probs, reason
    out = np.array(mode_traj, dtype=np.float64, copy=True)
    probs = np.array(mode_probs, dtype=np.float64, copy=True)
    cv = constant_velocity_traj(past_states, mode_traj.shape[2], dt)
    rows = np.flatnonzero(reason)
    out[rows] = cv[rows][:, None]
    probs[rows] = 0.0
    probs[rows, 0] = 1.0
    if drop.any():
        r, m = np.nonzero(drop)
        out[r, m] = cv[r]
        probs[r, m] = 0.0
        probs[r] /= probs[r].sum(axis=1, keepdims=True)  # the most likely mode stays, so the sum is > 0
        order = np.argsort(-probs, axis=1, kind="stable")  # the dropped modes last
        rr = np.arange(out.shape[0])[:, None]
        out, probs = out[rr, order], probs[rr, order]
    return out.astype(mode_traj.dtype), probs, reason


def reason_names(reason: np.ndarray) -> List[str]:
    return [REASONS[int(r)] for r in reason]
