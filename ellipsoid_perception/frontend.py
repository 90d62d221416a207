"""
Perception's per-frame front end: one policy for the node, replay and the closed loop.

:class:`PerceptionFrontEnd` takes one frame (stamp, frame id, points in that frame) and

1. moves the points into the fixed frame with the pose of their frame at the frame's stamp:
   either from the caller's resolver (the node's tf2 lookup) or, by default, the odometry path
   (:meth:`PerceptionFrontEnd.frame_pose`): the robot frame (``base_frame``, the odometry
   child frame) or a sensor frame with a static pose on it (``sensor_offsets``), composed with
   the odometry pose nearest in time, which must be within ``max_pose_age_s``. Any other frame
   is rejected as ``'unknown_frame'``, never guessed (DESIGN §5); so is a frame without a frame
   id (``'frame_id'``);
2. applies the stamp rules: a stamp equal to the last frame's is rejected (the same frame
   twice would give a zero time step), a stamp before it resets the core (a bag loop), and so
   does a switch between source stamps and receive times (below: a time step across two
   clocks means nothing); a non-finite stamp is rejected;
3. runs the core's ``update``, given the sensor origin when the core wants it
   (``wants_sensor_origin``: segmentation, the beams' evidence; where the sensor was,
   :meth:`PerceptionFrontEnd._place`);
   a core error rejects the frame and resets the core, so one bad frame never stops a node;
   drops every track row that is not publishable (non-finite, or
   radii not > 0, see :func:`row_problem`; the core is then reset so the obstacle comes back
   next frame from its points), hands the rest to the caller's ``on_answer`` (publish them),
   and only then runs the core's deferred background step, which never changes this frame's
   answer (DESIGN §5).

A live sensor's stamps are checked first by :meth:`PerceptionFrontEnd.frame_stamp`, which the
node calls with the receive time: a stamp of zero, or the same as the previous frame's, is a
sensor without proper stamps and is replaced by the receive time, so it still gets answers.
Replay and the closed loop do not call it (their stamps are the recorded or simulated ones).
Every freshness test is written ``not (age <= limit)``, so a NaN age or limit means stale.

It returns a :class:`FrameResult` or a :class:`Rejection` whose ``reason`` is a short stable
key the caller counts. Pure Python: no rclpy, no message types.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
import time
from typing import Any, Callable, Mapping, Protocol, Sequence

from ellipsoid_common.track import Track, TRACK_FIELDS
from ellipsoid_perception.poses import compose, IDENTITY, Pose, PoseHistory, transform_xy
import numpy as np

# [s] a zero stamp is a real one while the caller's clock reads this close to zero (sim time at
# its start: the first cloud of a simulator is stamped 0.0); beyond it a zero means "unstamped".
ZERO_CLOCK_S = 1.0


class CoreLike(Protocol):
    """
    What the front end needs of a perception core (``EllipsoidPerception`` is one).

    Optional: ``run_background()`` (deferred work), ``last_stats`` (a mapping of numbers) and
    ``last_points`` (the cleaned points the frame used).
    """

    def update(self, points_xy: np.ndarray, stamp: float) -> list[Track]:
        """
        Return the tracks after this frame.

        A core whose ``wants_sensor_origin`` is true also takes ``sensor_origin=(x, y)``.
        """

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


# (stamp [s], frame id) -> that frame's pose in the fixed frame then, or why it is not known.
FrameResolver = Callable[[float, str], 'Pose | Rejection']


@dataclass
class FrameResult:
    """What one accepted frame gave."""

    tracks: list[Track]                 # the publishable tracks (what on_answer was given)
    points: np.ndarray                  # (n, 2) [m] fixed-frame points the core used
    compute_ms: float                   # wall time of the core's update [ms]
    stats: dict[str, float] = field(default_factory=dict)  # core's last_stats, after background
    jump_from_s: float | None = None    # the previous stamp when a jump reset the core
    dropped_rows: list[tuple[int, str]] = field(default_factory=list)  # (track id, why)

    @property
    def tracker_reset(self) -> bool:
        """Whether the core was reset before this frame (time went back, or changed clock)."""
        return self.jump_from_s is not None


class PerceptionFrontEnd:
    """
    The pose history, the stamp rules and the core of one perception instance.

    :param core: the perception core (``EllipsoidPerception`` or a stand-in).
    :param fixed_frame: frame of the output; points in it are used as they are.
    :param max_pose_age_s: largest |frame stamp - pose stamp| [s] of the pose used.
    :param history_length: poses kept (None: all, for replay, which loads a whole bag).
    :param sensor_offsets: sensor frame -> its static pose ``(x, y, yaw)`` on the robot (in
        ``base_frame``); frames neither listed nor ``base_frame`` nor the fixed frame are
        unknown.
    :param base_frame: the robot frame: the odometry's child frame.
    """

    def __init__(self, core: CoreLike, fixed_frame: str = 'odom', max_pose_age_s: float = 0.5,
                 history_length: int | None = None,
                 sensor_offsets: Mapping[str, Sequence[float]] | None = None,
                 base_frame: str = 'base_link') -> None:
        self.core = core
        self.fixed_frame = fixed_frame
        self.max_pose_age_s = max_pose_age_s
        self.poses = PoseHistory(history_length)
        self.base_frame = base_frame
        self.sensor_offsets: dict[str, Pose] = {}
        self.set_sensor_offsets(sensor_offsets)
        self._last_stamp_s: float | None = None
        self._last_source_s: float | None = None   # the last live frame's own stamp
        self._receive_time = False         # the next frame's stamp is a receive time
        self._last_receive_time: bool | None = None   # ... and the last accepted frame's

    def set_sensor_offsets(self, offsets: Mapping[str, Sequence[float]] | None) -> None:
        """Replace the static sensor poses on the robot (frame -> ``(x, y, yaw)``)."""
        self.sensor_offsets = {frame: (float(x), float(y), float(yaw))
                               for frame, (x, y, yaw) in (offsets or {}).items()}

    def known_frames(self) -> list[str]:
        """Return the frames the odometry path can place: fixed, robot and sensor frames."""
        return [self.fixed_frame, self.base_frame, *sorted(self.sensor_offsets)]

    def replace_core(self, core: CoreLike) -> None:
        """Use a new core from the next frame on (a config change); the stamp rules restart."""
        self.core = core
        self._last_stamp_s = None
        self._last_source_s = None
        self._last_receive_time = None

    # ------------------------------------------------------------------ odometry
    def add_pose(self, stamp_s: float, frame_id: str, pose: Sequence[float],
                 child_frame: str = '') -> Rejection | bool:
        """
        Store the robot's pose ``(x, y, yaw)`` in ``frame_id`` at ``stamp_s`` [s].

        The values are the adapter's to check (``sensor_conversions.odometry_pose``: it sees
        the quaternion); the frames are checked here, where the fixed and robot frames are
        known.

        :param child_frame: the odometry's ``child_frame_id`` ('' = not given: the robot frame).
        :return: a :class:`Rejection` (``'odom_frame'``) for a pose in another frame (an empty
            frame id is taken to be the fixed frame), ``'odom_child_frame'`` for the pose of
            another body than ``base_frame``, or ``'odom_stamp'`` for a non-finite stamp, else
            whether the history was cleared (time went backwards).
        """
        if not math.isfinite(stamp_s):
            return Rejection('odom_stamp', f'odometry stamp is {stamp_s}')
        if frame_id and frame_id != self.fixed_frame:
            return Rejection('odom_frame', f'odometry in {frame_id!r}, fixed frame is '
                                           f'{self.fixed_frame!r}')
        if child_frame and child_frame != self.base_frame:
            return Rejection('odom_child_frame', f'odometry of {child_frame!r}, base frame is '
                                                 f'{self.base_frame!r}')
        return self.poses.add(stamp_s, pose)

    def frame_pose(self, stamp_s: float, frame_id: str) -> Pose | Rejection:
        """
        Return the pose of ``frame_id`` in the fixed frame at ``stamp_s`` (the odometry path).

        The robot frame is the odometry pose nearest in time; a sensor frame is that pose
        composed with the sensor's static offset. Any other frame is ``'unknown_frame'``.
        """
        if frame_id == self.fixed_frame:
            return IDENTITY
        offset = IDENTITY if frame_id == self.base_frame else self.sensor_offsets.get(frame_id)
        if offset is None:
            return Rejection('unknown_frame', f'cloud in {frame_id!r}, known frames: '
                                              f'{", ".join(self.known_frames())}')
        found = self.poses.nearest(stamp_s)
        if found is None:
            return Rejection('no_odometry', f'cloud in {frame_id!r} and no odometry yet')
        dt, robot = found
        if not dt <= self.max_pose_age_s:   # NaN (age or limit) is stale, never fresh
            return Rejection('stale_odometry', f'nearest odometry is {dt:.3f} s from the '
                                               f'cloud stamp')
        return compose(robot, offset)

    def place(self, stamp_s: float, frame_id: str, points: np.ndarray,
              resolve: FrameResolver | None = None) -> np.ndarray | Rejection:
        """
        Return ``points`` (given in ``frame_id``) in the fixed frame, or why they cannot be.

        :param resolve: ``resolve(stamp_s, frame_id)`` returns the pose of ``frame_id`` in the
            fixed frame at ``stamp_s`` or why it is not known (the node's tf2 lookup); called
            only for a named frame other than the fixed one. None: :meth:`frame_pose`.
        """
        placed = self._place(stamp_s, frame_id, points, resolve)
        return placed if isinstance(placed, Rejection) else placed[0]

    def _place(self, stamp_s: float, frame_id: str, points: np.ndarray,
               resolve: FrameResolver | None) -> tuple[np.ndarray, np.ndarray | None] | Rejection:
        """
        Return :meth:`place`'s points and where the sensor was in the fixed frame (None: unknown).

        The sensor position is the origin of ``frame_id`` at ``stamp_s``; for points already in
        the fixed frame it is the robot's (odometry nearest in time, if fresh): what the
        range-adaptive segmentation measures ranges from.
        """
        if not frame_id:
            return Rejection('frame_id', 'empty header.frame_id')
        if frame_id == self.fixed_frame:
            robot = self.frame_pose(stamp_s, self.base_frame)
            return points, None if isinstance(robot, Rejection) else np.asarray(robot[:2])
        pose = (resolve or self.frame_pose)(stamp_s, frame_id)
        if isinstance(pose, Rejection):
            return pose
        return transform_xy(points, pose), np.asarray(pose[:2], dtype=float)

    # ------------------------------------------------------------------ frames
    def frame_stamp(self, stamp_s: float, receive_s: float, time_offset_s: float = 0.0
                    ) -> tuple[float, str]:
        """
        Return the stamp [s] to process a live frame with, and why it was replaced ('' if not).

        A kept stamp is :func:`sensor_stamp` (``stamp_s`` + ``time_offset_s``, the sensor's
        configured time offset); a replaced one is the receive time as it is.

        A zero stamp (``'zero_stamp'``; unless the caller's clock itself reads within
        ``ZERO_CLOCK_S`` of zero: a simulator's first frame under ``use_sim_time``, whose
        replacement would switch clocks on the next frame and reset every track) or one equal
        to the previous frame's source stamp
        (``'repeated_stamp'``, zero or not: a sensor that does not stamp, or stamps with a
        frozen clock, and which would otherwise be rejected frame after frame) is replaced by
        ``receive_s``, the caller's clock when the frame arrived. The replaced stamp then goes
        through the ordinary rules of :meth:`process`: only a receive time equal to the last
        one (the node clock stopped too) is rejected as a duplicate, and a switch between the
        two clocks resets the core (the sensor's clock need not be the node's: a Kalman step
        across them could span years).
        """
        previous, self._last_source_s = self._last_source_s, stamp_s
        why = ''
        if stamp_s == 0.0 and not abs(receive_s) <= ZERO_CLOCK_S:
            why = 'zero_stamp'
        elif previous is not None and stamp_s == previous:
            why = 'repeated_stamp'
        self._receive_time = bool(why)
        return (receive_s, why) if why else (sensor_stamp(stamp_s, time_offset_s), '')

    def process(self, stamp_s: float, frame_id: str, points: np.ndarray,
                on_answer: Callable[[list[Track]], None] | None = None,
                resolve: FrameResolver | None = None,
                sensor_origin: Sequence[float] | None = None) -> FrameResult | Rejection:
        """
        Run one frame through the steps of the module docstring.

        :param stamp_s: the frame's source stamp [s], or what :meth:`frame_stamp` made of it
            (velocities use stamps; arrival time only for a sensor without stamps).
        :param frame_id: the frame ``points`` are in.
        :param points: (n, 2) points [m]; non-finite rows and the size cap are the core's.
        :param on_answer: called with the publishable tracks before the background step
            (publish here).
        :param resolve: see :meth:`place` (None: the odometry path).
        :param sensor_origin: where the beams came from ``(x, y)`` [m, fixed frame], for a
            caller that knows it (the sim) and a core that uses it (``wants_sensor_origin``:
            segmentation, the beams' evidence); None: where :meth:`_place` puts the sensor.
        """
        receive_time, self._receive_time = self._receive_time, False   # set by frame_stamp
        if not math.isfinite(stamp_s):
            return Rejection('stamp_nonfinite', f'frame stamp is {stamp_s}')
        found = self._place(stamp_s, frame_id, points, resolve)
        if isinstance(found, Rejection):
            return found
        placed, origin = found
        core = self.core
        if not getattr(core, 'wants_sensor_origin', False):
            sensor_origin = None
        elif sensor_origin is None:
            sensor_origin = origin
        jump_from = self._check_stamp(stamp_s, receive_time)
        if isinstance(jump_from, Rejection):
            return jump_from
        started = time.perf_counter()
        try:
            tracks = list(core.update(placed, stamp_s) if sensor_origin is None
                          else core.update(placed, stamp_s, sensor_origin=sensor_origin))
        except Exception as error:  # noqa: BLE001 - a bad frame must not stop the caller
            core.reset()
            return Rejection('core_error', f'{type(error).__name__}: {error}', error)
        compute_ms = (time.perf_counter() - started) * 1e3
        used = getattr(core, 'last_points', None)
        tracks, dropped = publishable(tracks)
        if on_answer is not None:
            on_answer(tracks)
        background = getattr(core, 'run_background', None)
        if dropped:
            core.reset()    # a bad row's state is not trusted: the obstacle restarts from points
        elif callable(background):
            background()
        stats = _numbers(getattr(core, 'last_stats', None))
        return FrameResult(tracks=tracks, points=placed if used is None else used,
                           compute_ms=compute_ms, stats=stats, jump_from_s=jump_from,
                           dropped_rows=dropped)

    def _check_stamp(self, stamp_s: float, receive_time: bool) -> Rejection | float | None:
        """Apply the stamp rules; return a rejection, the previous stamp (reset) or None."""
        last = self._last_stamp_s
        if last is not None and stamp_s == last:
            return Rejection('duplicate_stamp', 'same stamp as last frame')
        switched = self._last_receive_time not in (None, receive_time)
        self._last_stamp_s, self._last_receive_time = stamp_s, receive_time
        if last is not None and (stamp_s < last or switched):
            self.core.reset()
            return last
        return None


def sensor_stamp(stamp_s: float, time_offset_s: float) -> float:
    """
    Return when a sensor measured [s]: its header stamp plus its configured time offset.

    A driver that stamps a scan when it arrives (after the revolution and the serial link) is
    late by a constant; the offset (``scan_time_offset_s``, negative for late stamps) corrects
    the stamp before the pose lookup places the points and before the tracker takes time
    steps from it. The node (:meth:`PerceptionFrontEnd.frame_stamp`), ``ellipsoid-nav replay``
    and the tracking benchmark's bag source all go through here.
    """
    return float(stamp_s) + float(time_offset_s)


def row_problem(track: Track) -> str:
    """
    Return why ``track`` must not be published as an ``/ellipses`` row ('' when it may be).

    Every value must be finite (centre, radii, angle, velocities, variances, stamp), the radii
    > 0 and the variances >= 0: a consumer cannot keep clear of a NaN or a zero-size ellipse,
    and the planner would drop such a row, so the obstacle would vanish without a word.
    """
    for name in TRACK_FIELDS:
        value = float(getattr(track, name))
        if not math.isfinite(value):
            return f'{name} = {value}'
    for name in ('r1', 'r2'):
        if not getattr(track, name) > 0.0:
            return f'{name} = {getattr(track, name)} (must be > 0)'
    for name in ('var_vx', 'var_vy', 'var_omega'):
        if not getattr(track, name) >= 0.0:
            return f'{name} = {getattr(track, name)} (must be >= 0)'
    return ''


def publishable(tracks: Sequence[Track]) -> tuple[list[Track], list[tuple[int, str]]]:
    """Split ``tracks`` into the publishable ones and ``(id, reason)`` of the others."""
    good: list[Track] = []
    dropped: list[tuple[int, str]] = []
    for track in tracks:
        problem = row_problem(track)
        if problem:
            dropped.append((track.id, problem))
        else:
            good.append(track)
    return good, dropped


def _numbers(stats: Any) -> dict[str, float]:
    """Return the numeric entries of a core's ``last_stats`` (any mapping, or None)."""
    return {k: float(v) for k, v in dict(stats or {}).items()
            if isinstance(v, (int, float, np.number))}
