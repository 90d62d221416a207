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
6. otherwise plan; a solve that fails (IPOPT error, failure, non-finite result) already
   returns the brake command, and :func:`supervise` reports it as ``solver_failed``.
   Before the solve, an ellipse that holds the vehicle centre at least
   ``bridged_ellipse_depth`` deep is left out (:func:`free_space_tracks`): the vehicle cannot
   be inside an obstacle, so that ellipse bridged free space (issue 16: a laser's clusters
   across a gap, up to 10 m long, with the vehicle inside); kept, its collision slack pushes
   the vehicle toward the ellipse's nearest boundary, through whatever real obstacle is there.
   ``Command.bridged_ellipses`` counts them.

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

from dataclasses import dataclass
import math
from typing import Protocol, Sequence

from ellipsoid_common.ellipse import Ellipse
from ellipsoid_common.track import Track
from ellipsoid_planner.config import PlannerConfig, PlannerNodeConfig
from ellipsoid_planner.reference_path import ReferencePath
import numpy as np

ZERO, BRAKE, PLAN = 'zero', 'brake', 'plan'   # the actions
# Boundary samples of the depth test: the distance to the sampled boundary exceeds the true one
# by at most ~half the spacing, 2 pi r2 / 512 (0.06 m for a 10 m ellipse).
DEPTH_SAMPLES = 512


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

    def set_odometry(self, state: np.ndarray, now: float) -> None:
        """Store a (finite) vehicle state that arrived at ``now``."""
        self.state, self.odom_received = state, now

    def set_ellipses(self, tracks: Sequence[Track], now: float) -> None:
        """Store an ellipse message (possibly empty: free space) that arrived at ``now``."""
        self.tracks, self.ellipses_received = tuple(tracks), now

    def at(self, now: float) -> PlannerInputs:
        """Return the inputs with their ages at ``now``."""
        return PlannerInputs(
            now, self.state, now - self.odom_received if self.state is not None else math.inf,
            self.goal, self.tracks,
            None if self.ellipses_received is None else now - self.ellipses_received,
            self.path, now - self.path_received)


@dataclass(frozen=True)
class Decision:
    """
    What to do this period and why.

    ``reason`` is a short stable key (tests, counters); ``message`` the log line; ``warn`` its
    level (warning or info); ``throttle_s`` how often a repeat of it is worth logging.
    """

    action: str                  # ZERO, BRAKE or PLAN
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
    bridged_ellipses: int = 0      # ellipses left out: the vehicle deep inside (rule 6)


class Planner(Protocol):
    """What :func:`supervise` needs of ``MpcPlanner``."""

    config: PlannerConfig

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


def free_space_tracks(tracks: Sequence[Track], position: np.ndarray, depth_m: float
                      ) -> tuple[tuple[Track, ...], int]:
    """
    Return the tracks without those holding ``position`` ``depth_m`` deep, and how many went.

    ``depth_m`` 0 keeps every track.
    """
    if not depth_m > 0.0:
        return tuple(tracks), 0
    kept = tuple(t for t in tracks if depth_inside(t, position) < depth_m)
    return kept, len(tracks) - len(kept)


def supervise(planner: Planner, inputs: PlannerInputs, rules: PlannerNodeConfig) -> Command:
    """
    Decide, then act: zero force, the brake, or the MPC's first force.

    A solve that did not succeed gives the MPC's brake result with the decision
    ``solver_failed`` (the result's ``status`` says why). With a path, its carrot is advanced
    first (whatever the decision, so progress follows the vehicle) and is the MPC's goal.
    """
    target = inputs.goal
    if inputs.path is not None and inputs.state is not None:
        target = inputs.path.follow(inputs.state[0:2], planner.config.path_lookahead)
    decision = decide(inputs, planner.config, rules)
    if decision.action == ZERO:
        return Command(np.zeros(2), decision)
    if decision.action == BRAKE:
        return Command(planner.brake_command(inputs.state), decision)
    tracks, bridged = free_space_tracks(inputs.tracks, inputs.state[0:2],
                                        rules.bridged_ellipse_depth)
    result = planner.solve(inputs.state, target, tracks, inputs.now)
    if not result.ok:
        decision = Decision(BRAKE, 'solver_failed', f'MPC {result.status}', True, 2.0)
    return Command(np.asarray(result.force, dtype=float), decision, result, bridged)
