"""
A differential-drive (unicycle) base under the point-mass MPC, by feedback linearisation.

The MPC keeps planning the paper's point mass, for the point ``P`` a distance ``l``
(``unicycle_lookahead_m``) ahead of the axle along the heading ``theta``:
``P = p + l (cos theta, sin theta)``. Its velocity is
``P_dot = v (cos theta, sin theta) + l omega (-sin theta, cos theta)``: an invertible map of
``(v, omega)`` for ``l > 0``, so any velocity the plan wants for ``P`` is one ``(v, omega)``:

    v     = cos(theta) ux + sin(theta) uy
    omega = (-sin(theta) ux + cos(theta) uy) / l

(Oriolo, De Luca & Vendittelli 2002). ``P`` moves exactly as commanded (a holonomic point);
the axle follows it, and the heading turns towards the direction of travel by itself. A command
beyond the base's limits is scaled down as a whole (``v`` and ``omega`` by the same factor),
so ``P`` still moves in the direction the plan chose, only slower.

Collisions: the vehicle disc (radius ``r``) is centred on the axle, ``l`` behind ``P``; a disc
of radius ``r + l`` round ``P`` contains it for every heading, so the MPC plans ``P`` with
``vehicle_radius + l`` (:func:`point_planner_config`).

Commands: a period the supervisor plans gives the twist of the plan's next velocity of ``P``
(``trajectory[1]``), and so does a failed solve that follows the last plan; every other
decision (zero, brake, solver failure without a usable last plan) gives ``v = omega = 0``,
which a velocity-controlled base reaches at its own deceleration limits.
"""
from __future__ import annotations

import math

from ellipsoid_planner.config import config_replace, PlannerConfig, PlannerNodeConfig
from ellipsoid_planner.supervisor import Command, FOLLOW, PLAN
import numpy as np

UNICYCLE = 'unicycle'


def is_unicycle(rules: PlannerNodeConfig) -> bool:
    """Tell whether the node drives a unicycle base (``base_type: unicycle``)."""
    return rules.base_type == UNICYCLE


def point_state(axle_state: np.ndarray, heading: float, yaw_rate: float, lookahead: float
                ) -> np.ndarray:
    """
    Return ``[px, py, vx, vy]`` of the point ``lookahead`` [m] ahead of the axle.

    :param axle_state: the axle's ``[px, py, vx, vy]`` (velocity in the fixed frame) [m, m/s].
    :param heading: yaw [rad]; ``yaw_rate``: its rate [rad/s].
    """
    c, s = math.cos(heading), math.sin(heading)
    x, y, vx, vy = (float(value) for value in np.asarray(axle_state, dtype=float)[:4])
    return np.array([x + lookahead * c, y + lookahead * s,
                     vx - lookahead * yaw_rate * s, vy + lookahead * yaw_rate * c])


def planned_state(odometry_state: np.ndarray, heading: float, yaw_rate: float,
                  rules: PlannerNodeConfig) -> np.ndarray:
    """Return the state the MPC plans: the odometry's, or for a unicycle the point ahead."""
    if not is_unicycle(rules):
        return odometry_state
    return point_state(odometry_state, heading, yaw_rate, rules.unicycle_lookahead_m)


def twist_for_velocity(velocity: np.ndarray, heading: float, lookahead: float,
                       max_speed: float, max_yaw_rate: float) -> np.ndarray:
    """
    Return ``[v [m/s], omega [rad/s]]`` that moves the point ahead with ``velocity`` [m/s].

    The feedback linearisation of the module docstring, scaled down as a whole when ``|v|``
    or ``|omega|`` would exceed its limit (the direction of ``P``'s motion is kept). A
    non-finite velocity gives ``(0, 0)``.
    """
    ux, uy = (float(value) for value in np.asarray(velocity, dtype=float).reshape(2))
    if not (math.isfinite(ux) and math.isfinite(uy)):
        return np.zeros(2)
    c, s = math.cos(heading), math.sin(heading)
    v, omega = c * ux + s * uy, (-s * ux + c * uy) / lookahead
    scale = min(1.0, max_speed / abs(v) if v else 1.0,
                max_yaw_rate / abs(omega) if omega else 1.0)
    return np.array([v * scale, omega * scale])


def twist_command(command: Command, heading: float, rules: PlannerNodeConfig) -> np.ndarray:
    """
    Return the ``[v, omega]`` of one control period from the supervisor's ``command``.

    A planned period, or one following the last plan after a failed solve: the twist of the
    plan's next velocity of ``P`` (``trajectory[1]``); anything else: ``(0, 0)`` (module
    docstring).
    """
    if command.decision.action not in (PLAN, FOLLOW) or command.result is None:
        return np.zeros(2)
    return twist_for_velocity(np.asarray(command.result.trajectory)[1, 2:4], heading,
                              rules.unicycle_lookahead_m, rules.unicycle_max_speed_mps,
                              rules.unicycle_max_yaw_rate_rps)


def point_planner_config(config: PlannerConfig, rules: PlannerNodeConfig) -> PlannerConfig:
    """
    Return the MPC config the base needs: for a unicycle the disc grown by the lookahead.

    ``vehicle_radius`` stays the disc round the axle in the parameters; the MPC plans ``P``,
    ``l`` ahead of it, so it avoids obstacles with ``vehicle_radius + l`` (module docstring).
    """
    if not is_unicycle(rules):
        return config
    return config_replace(config, vehicle_radius=config.vehicle_radius
                          + rules.unicycle_lookahead_m)
