"""
The planner's safety decisions: plan, brake or send zero force, and why.

One place for the rules ``planner_node`` applies every control period and the in-process closed
loop applies every frame (issue 4), in this order:

1. no odometry yet, or odometry older than ``odom_timeout`` -> **zero** force (the loop cannot
   be closed: a brake computed from a stale velocity would push forever);
2. no goal and no path -> **brake** (hold position);
   a path received longer than ``path_timeout`` ago (0 = never) -> brake (``stale_path``);
3. goal reached (within ``goal_tolerance`` and slower than ``goal_speed_tolerance``) -> brake;
   with a path, the goal is the path's end, reached only once the carrot has got there;
4. no ellipse message yet -> brake with ``wait_for_ellipses`` (never drive blind at start-up),
   else plan in free space (with a warning);
5. the last ellipse message received longer than ``ellipses_timeout`` ago -> **brake**
   (``stale_ellipses``, a warning): perception is silent or every message since was refused
   (:mod:`ellipsoid_planner.input_guard`), so the obstacles may have moved anywhere; planning
   resumes by itself with the next good message. An empty message means free space;
6. otherwise plan. A solve that fails (IPOPT error, CPU or iteration cap, infeasible,
   non-finite result) returns the brake command, which is checked against nothing: at 10 m/s
   a straight brake runs metres along the velocity. With ``failure_action: follow_last_plan``
   :func:`supervise` sends the force of the present step of the last successful plan
   (:attr:`ellipsoid_planner.mpc.MpcPlanner.last_plan`, ``follow``,
   ``solver_failed_following_plan``): that plan was checked against the obstacles' predicted
   motion and, with ``terminal_speed`` 0, ends at rest inside the horizon. It brakes
   (``solver_failed_brake``) when there is no usable plan: none (the first solve, after
   ``reset``), run out (older than its horizon), solved for another goal (or a point off the
   followed path), or the vehicle off it by more than ``failure_drift_tolerance``
   (:func:`open_loop_drift`); and always with ``failure_action: brake``.
   Before the solve, an ellipse that holds the vehicle centre at least
   ``bridged_ellipse_depth`` deep is shrunk about its centre to the vehicle
   (:func:`free_space_tracks`, never dropped): the vehicle cannot be inside an obstacle, so
   the part round it is free space (issue 16: a laser's clusters across a gap, up to 10 m
   long, with the vehicle inside; or a loose covering ellipse a fast plan's slack entered);
   kept as it was, its collision slack pushes the vehicle toward the ellipse's nearest
   boundary, through whatever real obstacle is there; left out (the first version), the plan
   drove into the obstacle it covered (random seed 1001). ``Command.bridged_ellipses`` counts
   them (``bridged_ellipses`` on ``/diagnostics``).

**A goal or a path** (issue 14): the newer wins. Storing a goal in :class:`LatestInputs` drops
the path, storing a path drops the goal, and an empty path drops both (``no_goal``). With a
path the MPC is solved toward its carrot (:class:`ellipsoid_planner.reference_path.
ReferencePath`: ``path_lookahead`` metres along the path beyond the point nearest to the
vehicle, progress never going back), which :func:`supervise` advances every period; the guide
still steers round ellipses toward the carrot.

Inputs in the wrong frame or with unusable rows never reach :class:`LatestInputs`
(:mod:`ellipsoid_planner.input_guard` refuses them), so they end in rules 1 and 5. A new rule is
one more test in :func:`decide`, returning a :class:`Decision` with its own reason.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import math
from typing import Callable, Protocol, Sequence, TYPE_CHECKING

from ellipsoid_common.ellipse import Ellipse
from ellipsoid_common.track import Track
from ellipsoid_planner.config import PlannerConfig, PlannerNodeConfig
from ellipsoid_planner.reference_path import ReferencePath
import numpy as np

if TYPE_CHECKING:   # the supervisor itself needs no CasADi
    from ellipsoid_planner.mpc import LastPlan

ZERO, BRAKE, PLAN, FOLLOW = 'zero', 'brake', 'plan', 'follow'   # the actions (FOLLOW: last plan)
# Boundary samples of the depth test: the distance to the sampled boundary exceeds the true one
# by at most ~half the spacing, 2 pi r2 / 512 (0.06 m for a 10 m ellipse).
DEPTH_SAMPLES = 512
MIN_SHRUNK_AXIS_M = 0.01   # [m] a shrunk ellipse keeps at least this semi-axis (finite, > 0)
FAILURE_THROTTLE_S = 2.0   # [s] between repeats of one failed-solve line in the log
# The largest collision slack of a plan that may be followed open loop after a failed solve:
# slack s relaxes c >= 1 to c >= 1 - psi s (psi 0.15), so 0.1 keeps the plan within 1.5 % of the
# enlarged ellipse's level, inside the safety margin; a plan that cut deeper is not followed.
FOLLOW_MAX_SLACK = 0.1


@dataclass(frozen=True)
class PlannerInputs:
    """
    The latest inputs of one control period, with their ages.

    Ages are on the caller's clock (the node's ``get_clock()``, honouring ``use_sim_time``);
    ``now`` is on the clock of the track stamps. A ``path``, when given, is followed and
    ``goal`` ignored (:class:`LatestInputs` keeps only the newer of the two).
    """

    now: float                              # the present [s]
    state: np.ndarray | None                # [px, py, vx, vy] [m, m/s]; None = no odometry
    odom_age: float = math.inf              # since the odometry arrived [s]
    goal: np.ndarray | None = None          # [x, y] [m]; None = no goal
    tracks: tuple[Track, ...] = ()          # the latest ellipses
    ellipses_age: float | None = None       # since the last ellipse message [s]; None = never
    path: ReferencePath | None = None       # a global path to follow; None = none
    path_age: float = 0.0                   # since the path arrived [s]
    odom_stamp: float | None = None         # the odometry's header stamp [s]; None = unknown


@dataclass
class LatestInputs:
    """
    The latest inputs as they arrive (subscriptions store here), with when they arrived.

    Times are on one clock (the node's, or sim time in a replay) [s].
    """

    state: np.ndarray | None = None           # [px, py, vx, vy]
    odom_received: float = 0.0
    goal: np.ndarray | None = None            # [x, y]
    tracks: tuple[Track, ...] = ()
    ellipses_received: float | None = None    # None = never
    path: ReferencePath | None = None
    path_received: float = 0.0
    odom_stamp: float | None = None           # the odometry's header stamp [s]

    def set_goal(self, goal: np.ndarray) -> None:
        """Store a (finite) goal; it replaces any path (the newer wins)."""
        self.goal, self.path = goal, None

    def set_path(self, points: np.ndarray, now: float) -> None:
        """
        Store a (finite) path (n, 2) that arrived at ``now``; it replaces the goal.

        An empty path clears both: the vehicle holds position (``no_goal``).
        """
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        self.goal, self.path = None, ReferencePath(points) if len(points) else None
        self.path_received = now

    def set_odometry(self, state: np.ndarray, now: float, stamp: float | None = None) -> None:
        """Store a (finite) vehicle state that arrived at ``now``, measured at ``stamp``."""
        self.state, self.odom_received, self.odom_stamp = state, now, stamp

    def set_ellipses(self, tracks: Sequence[Track], now: float) -> None:
        """Store an ellipse message (possibly empty: free space) that arrived at ``now``."""
        self.tracks, self.ellipses_received = tuple(tracks), now

    def at(self, now: float) -> PlannerInputs:
        """Return the inputs with their ages at ``now``."""
        return PlannerInputs(
            now, self.state, now - self.odom_received if self.state is not None else math.inf,
            self.goal, self.tracks,
            None if self.ellipses_received is None else now - self.ellipses_received,
            self.path, now - self.path_received, self.odom_stamp)


@dataclass(frozen=True)
class Decision:
    """
    What to do this period and why.

    ``reason`` is a short stable key (tests, counters); ``message`` the log line; ``warn`` its
    level (warning or info); ``throttle_s`` how often a repeat of it is worth logging.
    """

    action: str                  # ZERO, BRAKE, PLAN or FOLLOW
    reason: str
    message: str = ''
    warn: bool = False
    throttle_s: float = 5.0


@dataclass
class Command:
    """The force to send [N] and how it came about (``result`` when the MPC ran)."""

    force: np.ndarray
    decision: Decision
    result: object | None = None   # an ``MpcResult`` when the MPC was solved
    bridged_ellipses: int = 0      # ellipses shrunk: the vehicle deep inside (rule 6)


class Planner(Protocol):
    """What :func:`supervise` needs of ``MpcPlanner``."""

    config: PlannerConfig
    last_plan: LastPlan | None     # the last successful plan (kept through failures)

    def brake_command(self, state: np.ndarray) -> np.ndarray:
        """Return the brake force [N]."""

    def solve(self, state: np.ndarray, goal: np.ndarray, tracks: Sequence[Track],
              t_now: float):
        """Return an ``MpcResult``."""


def goal_reached(state: np.ndarray, goal: np.ndarray, config: PlannerConfig) -> bool:
    """Tell whether the vehicle is at the goal and (almost) at rest."""
    return (float(np.hypot(*(state[0:2] - goal))) < config.goal_tolerance
            and float(np.hypot(*state[2:4])) < config.goal_speed_tolerance)


def arrived(inputs: PlannerInputs, config: PlannerConfig) -> bool:
    """Tell whether the goal, or the end of the path once the carrot is there, is reached."""
    if inputs.path is None:
        return goal_reached(inputs.state, inputs.goal, config)
    return inputs.path.at_end and goal_reached(inputs.state, inputs.path.end, config)


def decide(inputs: PlannerInputs, config: PlannerConfig, rules: PlannerNodeConfig
           ) -> Decision:
    """
    Return the decision for ``inputs`` (the rules of the module docstring, in order).

    :param config: the MPC config (goal tolerances).
    :param rules: the node config (odometry, ellipse and path timeouts,
        ``wait_for_ellipses``).
    """
    if inputs.state is None:
        return Decision(ZERO, 'no_odom', 'no odometry yet: publishing zero force', True)
    if inputs.odom_age > rules.odom_timeout:
        return Decision(ZERO, 'stale_odom', f'odometry is {inputs.odom_age:.2f} s old '
                        f'(> {rules.odom_timeout} s): publishing zero force', True)
    path = inputs.path
    if inputs.goal is None and path is None:
        return Decision(BRAKE, 'no_goal', 'no goal yet: braking', throttle_s=10.0)
    if path is not None and 0.0 < rules.path_timeout < inputs.path_age:
        return Decision(BRAKE, 'stale_path', f'path received {inputs.path_age:.1f} s ago '
                        f'(> {rules.path_timeout} s): braking until a new path or goal', True)
    if arrived(inputs, config):
        return Decision(BRAKE, 'goal_reached', 'goal reached: holding position',
                        throttle_s=10.0)
    if inputs.ellipses_age is None and rules.wait_for_ellipses:
        return Decision(BRAKE, 'no_ellipses',
                        'no ellipse message yet: braking until perception speaks')
    if inputs.ellipses_age is None:
        return Decision(PLAN, 'free_space', 'no ellipse message yet: planning in free space',
                        True)
    if inputs.ellipses_age > rules.ellipses_timeout:
        return Decision(BRAKE, 'stale_ellipses', f'last ellipse message {inputs.ellipses_age:.2f}'
                        f' s ago (> {rules.ellipses_timeout} s): braking until perception speaks',
                        True, 2.0)
    return Decision(PLAN, 'ok')


def depth_inside(track: Track, position: np.ndarray) -> float:
    """Return how deep ``position`` [m] lies inside the track's ellipse [m] (0: outside)."""
    ellipse = Ellipse(track.cx, track.cy, track.r1, track.r2, track.theta)
    if float(ellipse.level(np.asarray(position, dtype=float)[None, :2])[0]) > 1.0:
        return 0.0
    boundary = ellipse.boundary(DEPTH_SAMPLES)
    return float(np.min(np.linalg.norm(boundary - np.asarray(position)[:2], axis=1)))


def shrunk_to(track: Track, position: np.ndarray) -> Track:
    """
    Return ``track`` scaled about its centre so that ``position`` lies on its boundary.

    The semi-axes times ``sqrt(level)``, ``level`` < 1 the quadratic form at ``position``: the
    same shape, centre and motion, the vehicle on its edge (inside its grown constraint by the
    vehicle radius + margin, so the plan's slack pushes it outward, away from the core). An
    ellipse holding the vehicle deep inside either bridged free space (a laser's cluster
    across a gap) or covers its obstacle loosely (the covering ellipse of a box, which a fast
    plan's slack can take the vehicle into); shrunk, it still keeps the vehicle from its core,
    where leaving it out let the plan drive into that obstacle (random seed 1001, map sensing).
    """
    ellipse = Ellipse(track.cx, track.cy, track.r1, track.r2, track.theta)
    level = float(ellipse.level(np.asarray(position, dtype=float)[None, :2])[0])
    scale = math.sqrt(min(max(level, 0.0), 1.0))
    return dataclasses.replace(track, r1=max(track.r1 * scale, MIN_SHRUNK_AXIS_M),
                               r2=max(track.r2 * scale, MIN_SHRUNK_AXIS_M))


def free_space_tracks(tracks: Sequence[Track], position: np.ndarray, depth_m: float
                      ) -> tuple[tuple[Track, ...], int]:
    """
    Return the tracks with those holding ``position`` ``depth_m`` deep shrunk, and how many.

    Such an ellipse is scaled down to the vehicle (:func:`shrunk_to`), never dropped: the
    vehicle cannot be inside an obstacle, so the part round it is free space, and the rest
    still stands for the obstacle. ``depth_m`` 0 keeps every track as it is.
    """
    if not depth_m > 0.0:
        return tuple(tracks), 0
    out, shrunk = [], 0
    for track in tracks:
        if depth_inside(track, position) >= depth_m:
            out.append(shrunk_to(track, position))
            shrunk += 1
        else:
            out.append(track)
    return tuple(out), shrunk


def open_loop_drift(state: np.ndarray, planned: np.ndarray, time_left: float) -> float:
    """
    Return how far [m] the vehicle gets from a plan whose forces it follows open loop.

    Both move under the same forces, so the gap is ``dp + dv t`` for the position and velocity
    errors ``dp``, ``dv`` of ``state`` against the ``planned`` state now; its size is convex
    in ``t``, so the largest over the ``time_left`` [s] is at one end.
    """
    gap = np.asarray(state, dtype=float) - np.asarray(planned, dtype=float)
    return max(float(np.hypot(*gap[0:2])), float(np.hypot(*(gap[0:2] + gap[2:4] * time_left))))


def serves_target(plan_goal: np.ndarray, inputs: PlannerInputs, tolerance: float) -> bool:
    """
    Tell whether a plan solved toward ``plan_goal`` is for the present goal or path.

    A goal: within ``tolerance`` [m] of it. A path: its carrot moves along as the vehicle
    does, so the plan's goal must lie within ``tolerance`` of the path.
    """
    if inputs.path is None:
        return float(np.hypot(*(plan_goal - inputs.goal))) <= tolerance
    path = inputs.path
    nearest = path.point_at(path.nearest(plan_goal, 0.0, path.length))
    return float(np.hypot(*(plan_goal - nearest))) <= tolerance


def follow_step(plan: LastPlan | None, inputs: PlannerInputs, config: PlannerConfig,
                max_slack: float = FOLLOW_MAX_SLACK, open_loop_s: float = math.inf
                ) -> tuple[int, str]:
    """
    Return the step of ``plan`` to follow at ``inputs.now``, or ``-1`` and why there is none.

    Step ``i`` is the one whose force is held from ``t_solved + i dt``: the time since the
    solve rounded to steps. A plan that has run out (or lies in the future: a clock that went
    back), is for another goal, that the vehicle has left (:func:`open_loop_drift` above
    ``failure_drift_tolerance``), that used collision slack above :data:`FOLLOW_MAX_SLACK`, or
    a non-finite time is not followed. ``max_slack``: the slack limit (``inf``: none, for a
    plan that is the newest solve's, which inline control would send as well);
    ``open_loop_s``: the drift is checked over at most this long [s] (the plan's rest: inf),
    for a plan a newer one replaces by then (``solve_mode: async``).
    """
    if plan is None:
        return -1, 'no previous plan'
    age = inputs.now - plan.t_solved
    if not math.isfinite(age):
        return -1, f'the time since the last plan is {age}'
    if not plan.max_slack <= max_slack:
        return -1, f'the last plan used collision slack {plan.max_slack:.2f}'
    steps = len(plan.controls)
    step = int(round(age / plan.dt))
    if not 0 <= step < steps:
        return -1, f'the last plan ({age:.2f} s old) has run out'
    if not serves_target(plan.goal, inputs, config.goal_tolerance):
        return -1, 'the last plan was for another goal'
    drift = open_loop_drift(inputs.state, plan.trajectory[step],
                            min((steps - step) * plan.dt, open_loop_s))
    if not drift <= config.failure_drift_tolerance:     # NaN (a non-finite state) is off it
        return -1, f'the vehicle would be {drift:.2f} m off the last plan'
    return step, ''


def failed_solve(planner: Planner, inputs: PlannerInputs, result) -> Command:
    """
    Return the command after a failed solve: the last plan's present step, or the brake.

    Following, the command's result is the failed ``result`` with the plan's force of that
    step and the rest of the plan as its trajectory (what is sent and published); ``ok`` stays
    false. Each outcome has its own reason, logged at most every ``FAILURE_THROTTLE_S``.
    """
    config = planner.config
    why = 'failure_action brake'
    if config.failure_action == 'follow_last_plan':
        step, why = follow_step(planner.last_plan, inputs, config)
        if step >= 0:
            plan = planner.last_plan
            force = np.clip(plan.controls[step], -config.u_max, config.u_max)
            followed = dataclasses.replace(
                result, force=force, trajectory=plan.trajectory[step:].copy(),
                controls=plan.controls[step:].copy(),
                status=f'following the last plan, step {step} of {len(plan.controls)} '
                       f'({result.status})')
            return Command(force, Decision(
                FOLLOW, 'solver_failed_following_plan', f'MPC {result.status}: following the '
                f'last plan (step {step} of {len(plan.controls)})', True, FAILURE_THROTTLE_S),
                followed)
    return Command(np.asarray(result.force, dtype=float), Decision(
        BRAKE, 'solver_failed_brake', f'MPC {result.status}: braking ({why})', True,
        FAILURE_THROTTLE_S), result)


@dataclass(frozen=True)
class PlanningTick:
    """A tick the rules leave to the MPC: its decision, target [m] and (bridged) tracks."""

    decision: Decision
    target: np.ndarray
    tracks: list[Track]
    bridged: int          # ellipses shrunk to the vehicle (:func:`free_space_tracks`)


def rules_first(inputs: PlannerInputs, config: PlannerConfig, rules: PlannerNodeConfig,
                brake: Callable[[np.ndarray], np.ndarray]) -> Command | PlanningTick:
    """
    Return the command of rules 1-5 (zero force, ``brake(state)``), or what the MPC works on.

    With a path, its carrot is advanced first (whatever the decision, so progress follows the
    vehicle) and is the MPC's target. Shared by :func:`supervise` (inline) and
    :class:`ellipsoid_planner.async_solve.AsyncSolver`.
    """
    target = inputs.goal
    if inputs.path is not None and inputs.state is not None:
        target = inputs.path.follow(inputs.state[0:2], config.path_lookahead)
    decision = decide(inputs, config, rules)
    if decision.action == ZERO:
        return Command(np.zeros(2), decision)
    if decision.action == BRAKE:
        return Command(brake(inputs.state), decision)
    tracks, bridged = free_space_tracks(inputs.tracks, inputs.state[0:2],
                                        rules.bridged_ellipse_depth)
    return PlanningTick(decision, target, tracks, bridged)


def supervise(planner: Planner, inputs: PlannerInputs, rules: PlannerNodeConfig) -> Command:
    """
    Decide, then act: zero force, the brake, or the MPC's first force.

    A solve that did not succeed gives :func:`failed_solve`: the last plan's present step
    (``solver_failed_following_plan``) or the MPC's brake result (``solver_failed_brake``;
    the result's ``status`` says why the solve failed). With a path, its carrot is advanced
    first and is the MPC's goal (:func:`rules_first`).
    """
    # the brake looked up only when a rule brakes (a planner stand-in may have none)
    tick = rules_first(inputs, planner.config, rules, lambda state: planner.brake_command(state))
    if isinstance(tick, Command):
        return tick
    result = planner.solve(inputs.state, tick.target, tick.tracks, inputs.now)
    if not result.ok:
        return dataclasses.replace(failed_solve(planner, inputs, result),
                                   bridged_ellipses=tick.bridged)
    return Command(np.asarray(result.force, dtype=float), tick.decision, result, tick.bridged)
