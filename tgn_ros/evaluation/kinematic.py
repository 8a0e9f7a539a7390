"""Kinematic baselines from observed positions: constant velocity, constant acceleration, CTRV.

Inputs are map-frame positions on the 2 Hz grid (A actors): ``p0`` (A, 2) at t, ``p1`` at
t - dt, ``p2`` at t - 2 dt (``ok2`` (A,) False where t - 2 dt is not observed).  Outputs are
(A, T, 2) positions at t + k dt, k = 1..T.

* ``constant_velocity``: v = (p0 - p1) / dt, p_k = p0 + k dt v.
* ``constant_acceleration``: a along and across v from (v0 - v1) / dt (v1 from p1 - p2; a = 0
  without p2), p_k = p0 + v0 tau + a tau^2 / 2; the speed along the heading is not allowed to turn
  negative (a braking car stops, it does not reverse).
* ``ctrv``: constant turn rate (from the change of the motion direction between v1 and v0, zero
  below 1 m/s) and constant speed |v0|; the chord direction of v0 is advanced by half a step of
  turn to give the heading at t.
"""
from __future__ import annotations

import numpy as np

MIN_TURN_SPEED = 1.0  # m/s: below this the motion direction is noise; no turn rate


def _velocities(p0, p1, p2, ok2, dt):
    v0 = (p0 - p1) / dt
    v1 = np.where(ok2[:, None], (p1 - p2) / dt, v0)
    return v0, v1


def constant_velocity(p0: np.ndarray, p1: np.ndarray, horizon: int, dt: float) -> np.ndarray:
    v = (p0 - p1) / dt
    tau = dt * np.arange(1, horizon + 1)
    return p0[:, None, :] + tau[None, :, None] * v[:, None, :]


def constant_acceleration(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, ok2: np.ndarray, horizon: int,
                          dt: float) -> np.ndarray:
    v0, v1 = _velocities(p0, p1, p2, ok2, dt)
    a = (v0 - v1) / dt
    speed = np.hypot(v0[:, 0], v0[:, 1])
    u = np.where(speed[:, None] > 1e-6, v0 / np.maximum(speed, 1e-6)[:, None], 0.0)
    along = (a * u).sum(axis=1)
    tau = dt * np.arange(1, horizon + 1)
    # time to stop when braking: beyond it the car stands still
    t_stop = np.where(along < -1e-6, speed / np.maximum(-along, 1e-6), np.inf)
    te = np.minimum(tau[None, :], t_stop[:, None])          # (A, T)
    disp_along = speed[:, None] * te + 0.5 * along[:, None] * te ** 2
    across = a - along[:, None] * u
    disp = u[:, None, :] * disp_along[..., None] + 0.5 * across[:, None, :] * (te ** 2)[..., None]
    return p0[:, None, :] + disp


def ctrv(p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, ok2: np.ndarray, horizon: int, dt: float) -> np.ndarray:
    v0, v1 = _velocities(p0, p1, p2, ok2, dt)
    speed = np.hypot(v0[:, 0], v0[:, 1])
    th0 = np.arctan2(v0[:, 1], v0[:, 0])
    th1 = np.arctan2(v1[:, 1], v1[:, 0])
    s1 = np.hypot(v1[:, 0], v1[:, 1])
    turn_ok = (speed > MIN_TURN_SPEED) & (s1 > MIN_TURN_SPEED)
    w = np.where(turn_ok, ((th0 - th1 + np.pi) % (2 * np.pi) - np.pi) / dt, 0.0)
    th0 = th0 + 0.5 * dt * w  # the chord p1 -> p0 points along the heading at t - dt / 2
    tau = dt * np.arange(1, horizon + 1)
    th = th0[:, None] + w[:, None] * tau[None, :]
    small = np.abs(w) < 1e-4
    ws = np.where(small, 1.0, w)[:, None]
    dx = np.where(small[:, None], speed[:, None] * tau * np.cos(th0)[:, None],
                  speed[:, None] / ws * (np.sin(th) - np.sin(th0)[:, None]))
    dy = np.where(small[:, None], speed[:, None] * tau * np.sin(th0)[:, None],
                  speed[:, None] / ws * (np.cos(th0)[:, None] - np.cos(th)))
    return p0[:, None, :] + np.stack([dx, dy], axis=-1)


BASELINES = ("constant velocity", "constant acceleration", "CTRV")


def kinematic_predictions(p0, p1, p2, ok2, horizon: int, dt: float):
    """Name -> (A, T, 2) for every baseline in ``BASELINES``."""
    return {"constant velocity": constant_velocity(p0, p1, horizon, dt),
            "constant acceleration": constant_acceleration(p0, p1, p2, ok2, horizon, dt),
            "CTRV": ctrv(p0, p1, p2, ok2, horizon, dt)}
