"""
Perception's per-frame front end: one policy for the node, replay and the closed loop.

:class:`PerceptionFrontEnd` takes one frame (stamp, frame id, points in that frame) and

1. moves the points into the fixed frame: a frame other than the fixed frame is a sensor on
   the robot; its points go through the static sensor offset (zero unless given) and the
   odometry pose nearest in time to the frame's stamp, which must be within ``max_pose_age_s``
   (a frame without a frame id cannot be placed and is rejected);
2. applies the stamp rules: a stamp equal to the last frame's is rejected (the same frame
   twice would give a zero time step), a stamp before it resets the core (a bag loop);
3. runs the core's ``update`` (a core error rejects the frame and resets the core, so one bad
   frame never stops a node), hands the tracks to the caller's ``on_answer`` (publish them),
   and only then runs the core's deferred background step, which never changes this frame's
   answer (DESIGN §5).

It returns a :class:`FrameResult` or a :class:`Rejection` whose ``reason`` is a short stable
key the caller counts. Pure Python: no rclpy, no message types.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import time
from typing import Any, Callable, Mapping, Protocol, Sequence

from ellipsoid_common.track import Track
from ellipsoid_perception.poses import compose, IDENTITY, Pose, PoseHistory, transform_xy
import numpy as np


class CoreLike(Protocol):
    """
    What the front end needs of a perception core (``EllipsoidPerception`` is one).

    Optional: ``run_background()`` (deferred work), ``last_stats`` (a mapping of numbers) and
    ``last_points`` (the cleaned points the frame used).
    """

    def update(self, points_xy: np.ndarray, stamp: float) -> list[Track]:
        """Return the tracks after this frame."""

    def reset(self) -> None:
        """Forget every track and warm start."""


@dataclass(frozen=True)
class Rejection:
    """A frame or pose the front end did not use; ``reason`` is the counter key."""

    reason: str
    detail: str = ''
    error: BaseException | None = field(default=None, compare=False, repr=False)

    def __str__(self) -> str:
        """Return ``'reason: detail'`` (as the adapters' ``CloudRejected`` does)."""
        return f'{self.reason}: {self.detail}' if self.detail else self.reason


@dataclass
class FrameResult:
    """What one accepted frame gave."""

    tracks: list[Track]
    points: np.ndarray                  # (n, 2) [m] fixed-frame points the core used
    compute_ms: float                   # wall time of the core's update [ms]
    stats: dict[str, float] = field(default_factory=dict)  # core's last_stats, after background
    backwards_from_s: float | None = None   # the previous stamp when time went backwards

    @property
    def tracker_reset(self) -> bool:
        """Whether time went backwards and the core was reset before this frame."""
        return self.backwards_from_s is not None


class PerceptionFrontEnd:
    """
    The pose history, the stamp rules and the core of one perception instance.

    :param core: the perception core (``EllipsoidPerception`` or a stand-in).
    :param fixed_frame: frame of the output; points in it are used as they are.
    :param max_pose_age_s: largest |frame stamp - pose stamp| [s] of the pose used.
    :param history_length: poses kept (None: all, for replay, which loads a whole bag).
    :param sensor_offsets: sensor frame -> its pose on the robot (the odometry child frame);
        frames not listed are taken to be the robot frame itself.
    """

    def __init__(self, core: CoreLike, fixed_frame: str = 'odom', max_pose_age_s: float = 0.5,
                 history_length: int | None = None,
                 sensor_offsets: Mapping[str, Sequence[float]] | None = None) -> None:
        self.core = core
        self.fixed_frame = fixed_frame
        self.max_pose_age_s = max_pose_age_s
        self.poses = PoseHistory(history_length)
        self.sensor_offsets: dict[str, Pose] = {
            frame: tuple(float(v) for v in pose) for frame, pose in (sensor_offsets or {}).items()}
        self._last_stamp_s: float | None = None

    def replace_core(self, core: CoreLike) -> None:
        """Use a new core from the next frame on (a config change); the stamp rules restart."""
        self.core = core
        self._last_stamp_s = None

    # ------------------------------------------------------------------ odometry
    def add_pose(self, stamp_s: float, frame_id: str, pose: Sequence[float]
                 ) -> Rejection | bool:
        """
        Store the robot's pose ``(x, y, yaw)`` in ``frame_id`` at ``stamp_s`` [s].

        The values are the adapter's to check (``sensor_conversions.odometry_pose``: it sees
        the quaternion); the frame is checked here, where the fixed frame is known.

        :return: a :class:`Rejection` (``'odom_frame'``) for a pose in another frame (an empty
            frame id is taken to be the fixed frame), else whether the history was cleared
            (time went backwards).
        """
        if frame_id and frame_id != self.fixed_frame:
            return Rejection('odom_frame', f'odometry in {frame_id!r}, fixed frame is '
                                           f'{self.fixed_frame!r}')
        return self.poses.add(stamp_s, pose)

    def place(self, stamp_s: float, frame_id: str, points: np.ndarray) -> np.ndarray | Rejection:
        """Return ``points`` (given in ``frame_id``) in the fixed frame, or why they cannot be."""
        if not frame_id:
            return Rejection('frame_id', 'empty header.frame_id')
        if frame_id == self.fixed_frame:
            return points
        found = self.poses.nearest(stamp_s)
        if found is None:
            return Rejection('no_odometry', f'cloud in {frame_id!r} and no odometry yet')
        dt, robot = found
        if dt > self.max_pose_age_s:
            return Rejection('stale_odometry', f'nearest odometry is {dt:.3f} s from the '
                                               f'cloud stamp')
        sensor = compose(robot, self.sensor_offsets.get(frame_id, IDENTITY))
        return transform_xy(points, sensor)

    # ------------------------------------------------------------------ frames
    def process(self, stamp_s: float, frame_id: str, points: np.ndarray,
                on_answer: Callable[[list[Track]], None] | None = None
                ) -> FrameResult | Rejection:
        """
        Run one frame through the steps of the module docstring.

        :param stamp_s: the frame's source stamp [s] (velocities use stamps, never arrival).
        :param frame_id: the frame ``points`` are in.
        :param points: (n, 2) points [m]; non-finite rows and the size cap are the core's.
        :param on_answer: called with the tracks before the background step (publish here).
        """
        placed = self.place(stamp_s, frame_id, points)
        if isinstance(placed, Rejection):
            return placed
        backwards_from = self._check_stamp(stamp_s)
        if isinstance(backwards_from, Rejection):
            return backwards_from
        core = self.core
        started = time.perf_counter()
        try:
            tracks = list(core.update(placed, stamp_s))
        except Exception as error:  # noqa: BLE001 - a bad frame must not stop the caller
            core.reset()
            return Rejection('core_error', f'{type(error).__name__}: {error}', error)
        compute_ms = (time.perf_counter() - started) * 1e3
        used = getattr(core, 'last_points', None)
        if on_answer is not None:
            on_answer(tracks)
        background = getattr(core, 'run_background', None)
        if callable(background):
            background()
        stats = _numbers(getattr(core, 'last_stats', None))
        return FrameResult(tracks=tracks, points=placed if used is None else used,
                           compute_ms=compute_ms, stats=stats, backwards_from_s=backwards_from)

    def _check_stamp(self, stamp_s: float) -> Rejection | float | None:
        """Apply the stamp rules; return a rejection, the previous stamp (reset) or None."""
        last = self._last_stamp_s
        if last is not None and stamp_s == last:
            return Rejection('duplicate_stamp', 'same stamp as last frame')
        self._last_stamp_s = stamp_s
        if last is not None and stamp_s < last:
            self.core.reset()
            return last
        return None


def _numbers(stats: Any) -> dict[str, float]:
    """Return the numeric entries of a core's ``last_stats`` (any mapping, or None)."""
    return {k: float(v) for k, v in dict(stats or {}).items()
            if isinstance(v, (int, float, np.number))}
