"""
The speed governor: never outrun the loop's view of the obstacles.

The MPC plans against the obstacles as perception last saw them, extrapolated to when the
command acts (:mod:`ellipsoid_planner.latency`). How old that view is depends on the machine:
~0.07 s on a quiet one (perception ~30 ms, the solve ~30 ms), 0.15-0.4 s when four processes
share two loaded cores, where perception answers one cloud in two and the planner ticks every
second frame. At 10 m/s an obstacle view 0.3 s old is 3 m of travel the extrapolation has to
be right about, and the fast profile drives 10-13 m/s through Map-5.

:func:`speed_limit` turns the view's age into a speed, ``latency_speed_budget_m / age``: the
distance the vehicle may cover on one view. :func:`governed_force` keeps the command's
sideways part and its braking, and above the limit replaces its push along the velocity by
the brake back to the limit within one control period (at most ``u_max`` per axis). The next
solve plans from the slower state, so the MPC stays in charge; only its speed is bounded.
``latency_speed_budget_m`` 0 turns the governor off. The deterministic closed loop does not
use it (it has no latency).
"""
from __future__ import annotations

import dataclasses
import math
from typing import Sequence

from ellipsoid_common.track import Track
from ellipsoid_planner.config import PlannerConfig
from ellipsoid_planner.supervisor import Command, PlannerInputs
import numpy as np


def view_age_s(now: float, tracks: Sequence[Track], ellipses_age: float | None) -> float:
    """
    Return how old the obstacle view is at ``now`` [s]: since its newest track stamp.

    Without tracks (free space, or none yet) the age of the last ellipse message on the node
    clock stands in (``ellipses_age``; ``inf`` when there was none).
    """
    if tracks:
        return max(now - max(track.stamp for track in tracks), 0.0)
    return math.inf if ellipses_age is None else max(ellipses_age, 0.0)


def speed_limit(age_s: float, budget_m: float) -> float:
    """
    Return the speed limit [m/s] for a view ``age_s`` old (``inf`` when off or fresh).

    No view at all (``inf``: no ellipse message yet) is no limit either: the supervisor's
    ``wait_for_ellipses`` owns that case (brake, or plan in free space when the user chose it;
    a limit of 0 would hold the vehicle still against that choice).
    """
    if not budget_m > 0.0 or not 0.0 < age_s < math.inf:
        return math.inf
    return budget_m / age_s


def governed_force(force: np.ndarray, velocity: np.ndarray, limit_mps: float, dt: float,
                   mass: float, u_max: float) -> np.ndarray:
    """
    Return ``force`` [N] with its push along ``velocity`` bounded by ``limit_mps``.

    Below the limit the force is returned as it is. Above it the component along the
    velocity becomes the smaller of the command's own and the one that brakes to the limit in
    ``dt`` (``-m (|v| - limit) / dt``); the sideways component is kept; each axis is clipped
    to ``u_max``.
    """
    force = np.asarray(force, dtype=float)
    speed = float(np.hypot(*velocity))
    if not speed > limit_mps:
        return force
    direction = np.asarray(velocity, dtype=float) / speed
    along = float(force @ direction)
    brake = -mass * (speed - limit_mps) / dt
    governed = force + (min(along, brake) - along) * direction
    return np.clip(governed, -u_max, u_max)


def govern(command: Command, inputs: PlannerInputs, budget_m: float, config: PlannerConfig,
           period_s: float = 0.0) -> tuple[Command, float, bool]:
    """
    Return ``command`` with its force governed, the speed limit [m/s] and whether it bit.

    The limit is :func:`speed_limit` of the view's age at ``inputs.now`` (the time the command
    acts). The brake is sized for the longer of ``dt`` and ``period_s``, how long the command
    is expected to be held [s] (a starved planner's brake held 4 steps would otherwise reverse
    the vehicle). Zero-force commands (no or stale odometry) are left alone. The force of the
    command and of its MPC result (what the node publishes) are both replaced.
    """
    limit = speed_limit(view_age_s(inputs.now, inputs.tracks, inputs.ellipses_age), budget_m)
    if inputs.state is None or not math.isfinite(limit) or not np.any(command.force):
        return command, limit, False
    force = governed_force(command.force, inputs.state[2:4], limit, max(config.dt, period_s),
                           config.mass, config.u_max)
    if np.array_equal(force, command.force):
        return command, limit, False
    result = command.result
    if result is not None:
        result = dataclasses.replace(result, force=force)
    return dataclasses.replace(command, force=force, result=result), limit, True


class SpeedGovernor:
    """:func:`govern` with its last limit and a count of the commands it changed."""

    def __init__(self):
        self.limit_mps = math.inf
        self.limited = 0     # commands governed so far

    def govern(self, command: Command, inputs: PlannerInputs, budget_m: float,
               config: PlannerConfig, period_s: float = 0.0) -> Command:
        """Return ``command`` governed (:func:`govern`), keeping the limit and the count."""
        command, self.limit_mps, limited = govern(command, inputs, budget_m, config, period_s)
        self.limited += int(limited)
        return command

    def diagnostics(self) -> dict[str, object]:
        """Return the count and the last limit [m/s] (1000 = none) for /diagnostics."""
        return {'speed_limited': self.limited,
                'speed_limit_mps': round(min(self.limit_mps, 1e3), 2)}
