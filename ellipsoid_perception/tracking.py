"""
Obstacle matching and motion estimation over ellipses (§IV.B).

Each frame's ellipses are matched one-to-one to the existing tracks by the smallest distance of
the feature vector ``[xc, yc, r1, r2, theta]`` (the paper's ``fte``), after predicting each track
to the new stamp with its filtered velocity, so a fast mover still lands next to its previous
self. A match farther than ``match_gate`` starts a new track instead of stealing an id.

The paper's numerical derivative ``v = dx / dt``, ``omega = dtheta / dt`` is noisy because the
ellipses come from an approximation; like the paper we filter it, here with a constant-velocity
Kalman filter per track on ``[x, y, theta, vx, vy, omega]`` measuring ``[x, y, theta]``
(filterpy's ``KalmanFilter`` per track, or with ``kalman='batch'`` the same equations on all
tracks at once: ``predict_batch`` and ``update_batch``); ``tracker.motion.model: rigid_body``
takes the tracked point for a point of a turning body instead (:mod:`.rigid_model`).
A matched ellipse whose semi-axes changed since its last measurement (a refit, e.g. a cold
VB-GMM restart) has its centre moved by about as much without the obstacle moving, so before the
update the track's position covariance is widened along those axes
(:func:`shape_change_covariance`, ``shape_change_noise``): the shift goes into the position,
not into the velocity.
``theta`` is kept unwrapped inside the filter: an ellipse is symmetric, so each measured angle
(in [0, pi)) is taken modulo pi to the value nearest the prediction.

With ``motion_source='points'`` (a laser, ``config/perception_lidar.yaml``) the filter measures
where the track's last points went instead of where the new ellipse's centre is: the last
centre carried by the rigid motion that registers the last points onto this frame's
(:mod:`ellipsoid_perception.registration`), so a wall whose visible part slides with the robot
measures zero motion. After the update the filter's pose is moved by what the view changed
(the new centre minus the carried one), which goes into the position, never into the velocity.
When too few points pair the track coasts (velocity predicted, pose re-anchored).
With ``displacement_measurement`` the position is an exact anchor after each update
(:func:`~ellipsoid_perception.kalman.anchor_pose`), so each registration is a velocity
measurement of ``registration_noise_m`` / dt; along what the points cannot show its prior is
left unmeasured (``unobserved_noise_m``) unless it is rest for an established slow track
(``registration_fit``: the noise from each registration's own fit, :mod:`.registration_noise`).

Track management (``config/perception_lidar.yaml``; off by default): an unseen track is kept for
``max_coast_s`` as well as ``max_missed_frames`` (an occlusion lasts a time, not a frame count);
one matched again after ``reacquire_missed`` frames unseen gets a new track's velocity variance
(it may be on another obstacle now); with ``confirm_frames`` a new track that is only a piece of
an obstacle already tracked is published once matched that many frames. A track faster than
``moving_prior_speed`` has the registration's unobservable directions pulled toward its
prediction rather than rest (:meth:`Tracker._weak_prior`). ``association`` (point-fit tie-break,
longer coast of static tracks, re-identification of left-over tracks within a gate growing with
their unseen time) is :mod:`ellipsoid_perception.association`; its absorbed pieces (a left-over
piece on a matched track's points joins that measurement) :mod:`ellipsoid_perception.absorption`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import logging
import math

from ellipsoid_common.ellipse import wrap_angle_pi
from ellipsoid_common.track import Track
from ellipsoid_perception.absorption import absorb_pieces
from ellipsoid_perception.association import (contested, gated_assignment, keeps_static,
                                              point_fit, point_overlap, reacquired,
                                              restart_velocity, shared_costs)
from ellipsoid_perception.config import TrackerConfig
from ellipsoid_perception.geometry import Ellipse
from ellipsoid_perception.kalman import (anchor_pose, KalmanState, new_filter, predict_all,
                                         reset_velocity_covariance, update_batch)
from ellipsoid_perception.registration import best_motion, RigidMotion
from ellipsoid_perception.registration_noise import registration_position_noise
from ellipsoid_perception.rigid_model import (gate_turn, pose_step, transport_velocities,
                                              UNMEASURED_ANGLE_VAR)
from ellipsoid_perception.track_geometry import (canonical, is_near_circular,
                                                 shape_change_covariance, wrap_half_pi)
from filterpy.kalman import KalmanFilter
import numpy as np

_LOG = logging.getLogger(__name__)

_DUPLICATE_DT = 1e-9   # [s] stamps closer than this are the same frame


@dataclass
class _TrackState:
    """One live track: its filter, last measured shape and bookkeeping."""

    id: int  # noqa: A003 (the Track field's name)
    kf: KalmanFilter | KalmanState
    r1: float                 # last measured minor semi-axis [m]
    r2: float                 # last measured major semi-axis [m]
    measured: tuple           # last measured (cx, cy, r1, r2, theta) [m, m, m, m, rad]
    age: int = 1              # frames matched
    missed: int = 0           # consecutive frames unmatched
    seen_now: bool = True     # matched in the latest frame
    points: np.ndarray | None = None   # (n, 2) last measured points [m] (motion_source points)
    measured_stamp: float = 0.0        # stamp of the last measurement [s]
    registered_stamp: float = 0.0      # stamp of the last registered displacement [s]
    fragment: bool = False             # born as a piece of a tracked obstacle (_fragments)
    static_stamp: float = -math.inf    # last stamp the beams' evidence held it static [s]

    def predicted_features(self) -> np.ndarray:
        """``[xc, yc, r1, r2, theta]`` of the (already predicted) filter state."""
        x = self.kf.x
        return np.array([x[0], x[1], self.r1, self.r2, x[2]])


@dataclass
class Tracker:
    """
    Match ellipses frame to frame and estimate their linear and angular velocities.

    ``update(ellipses, stamp)`` returns the tracks of the ellipses seen in that frame (plus, if
    ``config.publish_missed``, the tracks coasting through missed frames), sorted by id. Ids are
    never reused within one ``Tracker``, even across ``reset()``.
    """

    config: TrackerConfig = field(default_factory=TrackerConfig)
    _tracks: list[_TrackState] = field(default_factory=list, init=False)
    _stamp: float | None = field(default=None, init=False)
    _next_id: int = field(default=0, init=False)
    _last_output: list[Track] = field(default_factory=list, init=False)
    resets: int = field(default=0, init=False)   # times time went backwards
    _now: float = field(default=0.0, init=False)  # stamp of the frame being processed [s]

    def __post_init__(self) -> None:
        if self.config.kalman not in ('batch', 'filterpy'):
            raise ValueError(f"kalman must be 'batch' or 'filterpy', got {self.config.kalman!r}")
        if self.config.motion.model == 'rigid_body' and self.config.kalman != 'batch':
            raise ValueError("motion.model 'rigid_body' needs kalman 'batch'")
        self.held_back = 0      # tracks not published last frame (confirm_frames)

    def reset(self) -> None:
        """Drop every track and forget the time (ids keep counting up)."""
        self._tracks = []
        self._stamp = None
        self._last_output = []

    # ---- the frame step --------------------------------------------------------------------
    def update(self, ellipses: list[Ellipse], stamp: float,
               point_sets: list[np.ndarray] | None = None,
               segments: list[int] | None = None) -> list[Track]:
        """
        Match ``ellipses`` seen at ``stamp`` [s] to the tracks and return the tracks.

        :param ellipses: this frame's ellipses (any ``r1``/``r2`` order, any ``theta``).
        :param stamp: source stamp [s]; only differences matter.
        :param point_sets: the (n, 2) points each ellipse covers [m]; used (and needed) by
            ``motion_source='points'``, ignored otherwise.
        :param segments: the segment of each ellipse (the pieces ``association.absorb_*``
            joins are of one segment; None: nothing is absorbed).
        """
        stamp = float(stamp)
        if self._stamp is not None:
            dt = stamp - self._stamp
            if abs(dt) < _DUPLICATE_DT:
                _LOG.warning('tracker: duplicate stamp %.9f, frame skipped', stamp)
                return list(self._last_output)
            if dt < 0.0:
                _LOG.warning('tracker: stamp went backwards (%.3f s -> %.3f s), reset',
                             self._stamp, stamp)
                self.resets += 1
                self.reset()
            else:
                self._predict(dt)
        measurements = [canonical(e) for e in ellipses]
        if self.config.motion_source != 'points' or point_sets is None:
            point_sets = [None] * len(measurements)
        self._now = stamp
        pairs, overlap = self._match(measurements, point_sets)
        absorbed: set[int] = set()
        if segments is not None:        # the pipeline passes them when absorb_min_share > 0
            measurements, point_sets, absorbed = absorb_pieces(
                measurements, point_sets, pairs, overlap,
                {m: (self._tracks[t].r1, self._tracks[t].r2) for t, m in pairs}, segments,
                self.config.association)
        matched_tracks = {t for t, _ in pairs}
        matched_meas = {m for _, m in pairs} | absorbed
        for track in self._tracks:
            track.seen_now = False
        self._reset_reacquired([self._tracks[t] for t, _ in pairs])
        self._correct_all([(self._tracks[t], measurements[m], point_sets[m])
                           for t, m in pairs])
        for index, track in enumerate(self._tracks):
            if index not in matched_tracks:
                track.missed += 1
        self._tracks = [t for t in self._tracks if self._keeps(t)]
        fragments = self._fragments(overlap, matched_tracks, matched_meas)
        for m, meas in enumerate(measurements):
            if m not in matched_meas:
                self._start(meas, point_sets[m], fragment=m in fragments)
        self._stamp = stamp
        self._last_output = self._output(stamp)
        return list(self._last_output)

    def set_velocity_uncertainty(self, track_ids: list[int], velocity_std: float,
                                 zero: bool) -> None:
        """
        Set the named tracks' linear velocity covariance to ``velocity_std^2 I``, uncorrelated.

        With ``zero`` (vx, vy) are also set to 0: evidence from outside the filter (the beams'
        occupancy grid, :mod:`ellipsoid_perception.occupancy`) says the obstacle's cells stay
        occupied. Without it the covariance is widened again so the filter picks up motion.
        Omega is left to the filter: a body spinning in place also keeps its cells occupied.

        :param velocity_std: [m/s] for vx and vy.
        """
        wanted = set(track_ids)
        for track in self._tracks:
            if track.id not in wanted:
                continue
            kf = track.kf
            if zero:
                kf.x[3:5] = 0.0
                track.static_stamp = self._now
            kf.P[3:5, :] = 0.0
            kf.P[:, 3:5] = 0.0
            kf.P[3:5, 3:5] = np.eye(2) * velocity_std ** 2

    def predicted_ellipses(self, stamp: float, min_age: int = 1) -> list[Ellipse]:
        """
        Return where each track's ellipse is expected at ``stamp`` [s], without changing state.

        The last measured shape, its centre and angle carried by the filtered velocities over
        the time since the last frame; only tracks matched at least ``min_age`` frames and
        still kept (coasting ones included). For the track-guided grouping of the segments
        (:func:`~ellipsoid_perception.segmentation.track_groups`), which runs before this
        frame's ``update``. Empty on the first frame and when time went backwards.
        """
        if self._stamp is None or stamp < self._stamp:
            return []
        dt = float(stamp) - self._stamp
        out = []
        for track in self._tracks:
            if track.age < min_age:
                continue
            x = track.kf.x
            out.append(Ellipse(float(x[0] + x[3] * dt), float(x[1] + x[4] * dt), track.r1,
                               track.r2, wrap_angle_pi(float(x[2] + x[5] * dt))))
        return out

    def track_speeds(self, min_age: int = 1) -> np.ndarray:
        """Return the filtered speed [m/s] of the tracks ``predicted_ellipses`` returns."""
        return np.array([math.hypot(t.kf.x[3], t.kf.x[4]) for t in self._tracks
                         if t.age >= min_age], dtype=float)

    # ---- steps -----------------------------------------------------------------------------
    def _keeps(self, track: _TrackState) -> bool:
        """
        Tell whether an unseen track still coasts (``max_missed_frames`` or ``max_coast_s``).

        A count of frames alone is 0.15 s at 20 Hz but 0.6 s at 5 Hz: an obstacle hidden
        behind another for half a second lost its id at one rate and kept it at the other.
        """
        if track.missed <= self.config.max_missed_frames:
            return True
        unseen_s = self._now - track.measured_stamp
        return unseen_s <= self.config.max_coast_s or keeps_static(
            track.static_stamp >= track.measured_stamp, unseen_s, self.config.association)

    def _reset_reacquired(self, matched: list[_TrackState]) -> None:
        """
        Reset the velocity covariance of tracks matched again after ``reacquire_missed`` frames.

        A track that coasted that long may be matched to another obstacle than its own (it
        was measured moving at 2 m/s, then matched to a wall where it kept 1.5 m/s for three
        seconds, bench tracking): its old velocity is then evidence of nothing, and with its
        small variance the filter would take tens of frames to let it go. Reset, the first
        measurement sets it (zero for a wall), as for a new track; the id is kept.
        """
        limit = self.config.reacquire_missed
        if limit <= 0:
            return
        for track in matched:
            if track.missed >= limit:
                reset_velocity_covariance(track.kf, self.config)

    def _predict(self, dt: float) -> None:
        predict_all([track.kf for track in self._tracks], dt, self.config)

    def _feature_distance(self, track: _TrackState, meas: tuple) -> float:
        """
        Euclidean distance of ``[xc, yc, r1, r2, theta]`` with theta modulo pi.

        The angle term is left out when either ellipse is near-circular (its axis is arbitrary).
        """
        pred = track.predicted_features()
        cx, cy, r1, r2, theta = meas
        d = [pred[0] - cx, pred[1] - cy, pred[2] - r1, pred[3] - r2]
        tol = self.config.circular_tolerance
        if not (is_near_circular(r1, r2, tol) or is_near_circular(track.r1, track.r2, tol)):
            d.append(self.config.theta_weight * float(wrap_half_pi(theta - pred[4])))
        return math.sqrt(sum(v * v for v in d))

    def _match(self, measurements: list[tuple], point_sets: list[np.ndarray | None] | None = None
               ) -> tuple[list[tuple[int, int]], np.ndarray | None]:
        """
        One-to-one assignment of minimum total distance, pairs beyond the gate refused.

        Then left-overs may be re-identified (``association.reacquire_speed_mps``, velocity
        restarted). Also returns the (T, M) point overlap when points were given.
        """
        if not self._tracks or not measurements:
            return [], None
        cost = self._cost_matrix(measurements)
        overlap = None
        if point_sets is not None and any(p is not None for p in point_sets):
            overlap = self._point_overlap(point_sets)
            cost = shared_costs(cost, overlap, self._point_fit(point_sets, overlap),
                                self.config.match_gate, self.config.overlap_min_share)
        pairs = gated_assignment(cost, self.config.match_gate)
        if self.config.association.reacquire_speed_mps <= 0.0:
            return pairs, overlap
        unseen_s = np.array([self._now - t.measured_stamp for t in self._tracks])
        extra = reacquired(cost, pairs, unseen_s, self.config.match_gate, self.config.association)
        for row, _ in extra:
            restart_velocity(self._tracks[row].kf, self.config.association,
                             lambda kf: reset_velocity_covariance(kf, self.config))
        return pairs + extra, overlap

    def _fragments(self, overlap: np.ndarray | None, matched_tracks: set[int],
                   matched_meas: set[int]) -> set[int]:
        """
        Return the unmatched measurements that are pieces of an obstacle already tracked.

        Such a measurement shares at least ``overlap_min_share`` of its points with the last
        points of a track that matched another measurement this frame: the clustering cut
        the obstacle differently, it is not a new one. With ``confirm_frames`` > 1 its new
        track is held back until it is seen again (most such pieces live one frame and would
        each be a new id); a measurement near no track's points is a new obstacle and is
        published at once.
        """
        if overlap is None or self.config.confirm_frames <= 1 or not matched_tracks:
            return set()
        rows = sorted(matched_tracks)
        shared = overlap[rows] >= self.config.overlap_min_share       # (matched T, M)
        return {m for m in np.flatnonzero(shared.any(axis=0)) if m not in matched_meas}

    def _point_fit(self, point_sets: list[np.ndarray | None], overlap: np.ndarray
                   ) -> np.ndarray | None:
        """Weighted point fit of the sharing pairs (``association.fit_weight``; None: off)."""
        cfg = self.config
        if cfg.association.fit_weight <= 0.0:
            return None
        shared = contested(overlap)
        rows = shared.any(axis=1)       # point_fit reads only the contested tracks' points
        carried = [self._carried_points(t) if rows[k] and t.points is not None else None
                   for k, t in enumerate(self._tracks)]
        return point_fit(carried, point_sets, shared, cfg.registration_gate_m,
                         cfg.association.fit_weight)

    def _carried_points(self, track: _TrackState) -> np.ndarray:
        """Return the track's last points moved by its predicted velocity to this frame [m]."""
        dt = self._now - track.measured_stamp
        return track.points + np.array([track.kf.x[3], track.kf.x[4]]) * dt

    def _point_overlap(self, point_sets: list[np.ndarray | None]) -> np.ndarray:
        """Share of each measurement's points near each track's carried last points, (T, M)."""
        carried = [None if t.points is None or t.points.shape[0] == 0 else self._carried_points(t)
                   for t in self._tracks]
        return point_overlap(carried, point_sets, self.config.registration_gate_m)

    def _cost_matrix(self, measurements: list[tuple]) -> np.ndarray:
        """
        ``_feature_distance`` of every (track, measurement) pair, (T, M), vectorised.

        The squares are summed in the same order as ``_feature_distance``, so the costs (and
        the assignment) are the same.
        """
        tol = self.config.circular_tolerance
        pred = np.array([track.predicted_features() for track in self._tracks])    # (T, 5)
        meas = np.array(measurements, dtype=float).reshape(-1, 5)                 # (M, 5)
        track_round = np.array([is_near_circular(t.r1, t.r2, tol) for t in self._tracks])
        meas_round = np.array([is_near_circular(m[2], m[3], tol) for m in measurements])
        diff = pred[:, None, :4] - meas[None, :, :4]
        total = diff[..., 0] ** 2 + diff[..., 1] ** 2 + diff[..., 2] ** 2 + diff[..., 3] ** 2
        angle = self.config.theta_weight * wrap_half_pi(meas[None, :, 4] - pred[:, None, 4])
        with_angle = ~(track_round[:, None] | meas_round[None, :])
        total = np.where(with_angle, total + angle * angle, total)
        return np.sqrt(total)

    def _measurement_noise(self, r1: float, r2: float) -> np.ndarray:
        cfg = self.config
        pos_var = cfg.measurement_noise_pos ** 2
        theta_var = cfg.measurement_noise_theta ** 2
        if is_near_circular(r1, r2, cfg.circular_tolerance):
            theta_var = UNMEASURED_ANGLE_VAR   # a near-circular ellipse has no angle
        return np.diag([pos_var, pos_var, theta_var])

    def _correct_all(self, matches: list[tuple[_TrackState, tuple, np.ndarray | None]]
                     ) -> None:
        """Correct every matched track with its measurement (batched when configured)."""
        if not matches:
            return
        by_points = [(t, m, p) for t, m, p in matches if p is not None and t.points is not None]
        if by_points:
            self._correct_by_points(by_points)
            done = {id(t) for t, _, _ in by_points}
            matches = [(t, m, p) for t, m, p in matches if id(t) not in done]
            if not matches:
                return
        pairs = [(t, m) for t, m, _ in matches]
        self._add_shape_change_noise(pairs)
        if self.config.kalman == 'filterpy':
            for (track, meas), (_, _, points) in zip(pairs, matches):
                self._correct(track, meas)
                track.points = points
            return
        z = np.array([self._unwrapped_measurement(track, meas) for track, meas in pairs])
        r = np.array([self._measurement_noise(meas[2], meas[3]) for _, meas in pairs])
        update_batch([track.kf for track, _ in pairs], z, r)
        for track, meas, points in matches:
            self._record(track, meas)
            track.points = points

    def _correct_by_points(self, matches: list[tuple[_TrackState, tuple, np.ndarray]]) -> None:
        """
        Measure each track's pose as its last pose carried by its points' registered motion.

        See the module docstring: ``z`` is the last filtered pose moved by the registration,
        the update turns the residual into velocity, and the filter's pose is then shifted by
        the view's change (new centre minus carried centre). A track whose registration pairs
        too few points coasts: ``z`` is its prediction (measuring the centre instead was
        measured to bring the phantom motion back on the Neato scan path: p90 0.16 -> 0.46 m/s),
        or, with ``displacement_measurement``, it is not updated at all.
        """
        cfg = self.config
        zs, rs, shifts, updated = [], [], [], []
        for track, meas, points in matches:
            centre = self._unwrapped_measurement(track, meas)
            dt = self._now - track.measured_stamp
            x = track.kf.x
            last = x[:3] - pose_step(x, dt)     # the pose the last update left
            motion = self._registered_motion(track, meas, points, last, dt)
            registered = self._registration_counts(track, motion)
            if registered:
                track.registered_stamp = self._now
                carried = motion.apply(last[:2])
                z = np.array([carried[0], carried[1], last[2] + motion.dtheta])
                if not cfg.registration_rotation:
                    z[2] = centre[2]
            else:
                self._forget_stale_velocity(track)
                z = np.array(x[:3], dtype=float)
            shifts.append(centre - z)
            # Without a registration there is no displacement to measure: the prediction is
            # kept as it is (an update with z = prediction would read as "the velocity is
            # confirmed", a new track's zero velocity included).
            if registered or not cfg.displacement_measurement:
                zs.append(z)
                free = registered and self._prior_is_no_evidence(track)
                free_var = cfg.registration_noise_m ** 2 + free * cfg.unobserved_noise_m ** 2
                fit = None
                if registered and cfg.registration_fit.model == 'fit':
                    fit = registration_position_noise(
                        motion, free_var, cfg.registration_gate_m, cfg.registration_fit, dt,
                        z[:2] - last[:2], z[:2] - x[:2], track.kf.P[:2, :2])
                rs.append(gate_turn(self._registration_noise(meas, motion if free else None, fit),
                                    z[2] - x[2], track.kf.P[2, 2], cfg.motion))
                updated.append(track)
        self._update_poses(updated, zs, rs)
        if cfg.motion.model == 'rigid_body':    # the velocity at the moved point
            transport_velocities([t.kf for t, _, _ in matches], np.array(shifts)[:, :2],
                                 cfg.motion)
        for (track, meas, points), shift in zip(matches, shifts):
            track.kf.x[:3] = track.kf.x[:3] + shift
            if cfg.displacement_measurement:
                anchor_pose(track.kf, cfg.motion.anchor_turn)
            self._record(track, meas)
            track.points = points

    def _registration_counts(self, track: _TrackState, motion: RigidMotion) -> bool:
        """
        Tell whether ``motion`` measures the track's displacement.

        It must pair at least ``registration_min_inliers`` of the last points and at least
        ``registration_min_pairs`` of them: a piece of one or two returns pairs with any
        return near it, whatever the piece did.
        """
        cfg = self.config
        if not motion.ok or motion.inlier_share < cfg.registration_min_inliers:
            return False
        pairs = motion.inlier_share * track.points.shape[0]
        return pairs + 1e-9 >= cfg.registration_min_pairs

    def _forget_stale_velocity(self, track: _TrackState) -> None:
        """
        Reset the velocity of a track with no registered displacement for too long.

        With ``displacement_measurement`` a frame without a registration measures nothing, so
        a velocity outlives its evidence (a wall piece of 2 returns, its registrations below
        ``registration_min_pairs``, coasted at 0.27 m/s for 2 s on the Neato scan path): past
        ``velocity_evidence_max_s`` it is zero with a new track's variance, as if never known.
        """
        cfg = self.config
        if cfg.velocity_evidence_max_s <= 0.0 or not cfg.displacement_measurement:
            return
        if self._now - track.registered_stamp > cfg.velocity_evidence_max_s:
            track.kf.x[3:] = 0.0
            reset_velocity_covariance(track.kf, cfg)

    def _update_poses(self, tracks: list[_TrackState], zs: list[np.ndarray],
                      rs: list[np.ndarray]) -> None:
        """Run the Kalman update of each track with its pose ``z`` and noise ``R``."""
        if not tracks:
            return
        if self.config.kalman == 'filterpy':
            for track, z, r in zip(tracks, zs, rs):
                track.kf.update(z, R=r)
            return
        update_batch([track.kf for track in tracks], np.array(zs), np.array(rs))

    def _prior_is_no_evidence(self, track: _TrackState) -> bool:
        """
        Tell whether the registration's prior along unobservable directions is no evidence.

        Rest counts for an established slow track (a wall: the issue's regularisation toward
        "static"); a track matched fewer than ``rest_prior_min_age`` frames has no known
        motion to rest on (a 5 m/s bar's first frames read as rest along itself), and a fast
        track's prior is its own prediction, which measured would only confirm itself.
        """
        return track.age < self.config.rest_prior_min_age or self._moves_fast(track)

    def _registration_noise(self, meas: tuple, motion: RigidMotion | None = None,
                            fit: np.ndarray | None = None) -> np.ndarray:
        """
        Return ``R`` of a pose measured by registration (3x3).

        ``_measurement_noise`` unless ``displacement_measurement``: then the position noise is
        ``registration_noise_m``, the error of one frame's registered displacement, plus
        ``unobserved_noise_m`` along the translation the surface leaves free (``motion``'s
        ``unobserved``; None: none added): there the registration returns its prior, which
        is no measurement where :meth:`_prior_is_no_evidence`. ``fit``: the position noise of
        ``tracker.registration_fit`` instead (:mod:`.registration_noise`).
        """
        cfg = self.config
        r = self._measurement_noise(meas[2], meas[3])
        if not cfg.displacement_measurement:
            return r
        r[0, 0] = r[1, 1] = cfg.registration_noise_m ** 2
        r[1, 0] = r[0, 1] = 0.0
        if fit is not None:
            r[:2, :2] = fit
        elif motion is not None and cfg.unobserved_noise_m > 0.0:
            xx, xy, yy = motion.unobserved
            r[:2, :2] += cfg.unobserved_noise_m ** 2 * np.array([[xx, xy], [xy, yy]])
        return r

    def _registered_motion(self, track: _TrackState, meas: tuple, points: np.ndarray,
                           last: np.ndarray, dt: float) -> RigidMotion:
        """Register the track's last points onto ``points`` (starts: zero, prediction, centre)."""
        cfg = self.config
        if track.points.shape[0] == 0 or points.shape[0] == 0:
            return RigidMotion()
        step = pose_step(track.kf.x, dt)
        angle = float(step[2])
        c, s = math.cos(angle), math.sin(angle)
        # Rotation about the last centre plus the predicted translation.
        px = last[0] + step[0] - (c * last[0] - s * last[1])
        py = last[1] + step[1] - (s * last[0] + c * last[1])
        predicted = RigidMotion(float(px), float(py), angle)
        shift = points.mean(axis=0) - track.points.mean(axis=0)
        by_centroid = RigidMotion(float(shift[0]), float(shift[1]))
        return best_motion(track.points, points, [predicted, by_centroid],
                           cfg.registration_gate_m, cfg.registration_iterations,
                           cfg.static_preference, cfg.registration_rotation,
                           pivot=last[:2], prior=self._weak_prior(track, predicted))

    def _weak_prior(self, track: _TrackState, predicted: RigidMotion) -> RigidMotion | None:
        """
        Return the motion the registration's unobservable directions are pulled toward.

        Rest (None) for a track slower than ``moving_prior_speed``, so a wall whose visible
        part slides stays static; the predicted motion for a faster one, so a moving bar
        keeps the motion along itself that its points cannot show.
        """
        return predicted if self._moves_fast(track) else None

    def _moves_fast(self, track: _TrackState) -> bool:
        """Tell whether the track is at least ``moving_prior_speed`` fast (0: never)."""
        threshold = self.config.moving_prior_speed
        return threshold > 0.0 and math.hypot(track.kf.x[3], track.kf.x[4]) >= threshold

    def _add_shape_change_noise(self, matches: list[tuple[_TrackState, tuple]]) -> None:
        """
        Widen each matched track's position covariance by the shift its change of shape explains.

        See :func:`shape_change_covariance`; done before the update, the same ``P`` for either
        filter implementation.
        """
        cfg = self.config
        if cfg.shape_change_noise <= 0.0:
            return
        for track, meas in matches:
            track.kf.P[:2, :2] += shape_change_covariance(
                track.measured, meas, cfg.shape_change_noise, cfg.circular_tolerance)

    @staticmethod
    def _unwrapped_measurement(track: _TrackState, meas: tuple) -> np.ndarray:
        """``[cx, cy, theta]`` with theta taken modulo pi nearest the prediction."""
        cx, cy, _, _, theta = meas
        predicted_theta = float(track.kf.x[2])
        theta_unwrapped = predicted_theta + float(wrap_half_pi(theta - predicted_theta))
        return np.array([cx, cy, theta_unwrapped])

    def _correct(self, track: _TrackState, meas: tuple) -> None:
        track.kf.update(self._unwrapped_measurement(track, meas),
                        R=self._measurement_noise(meas[2], meas[3]))
        self._record(track, meas)

    def _record(self, track: _TrackState, meas: tuple) -> None:
        """Keep the measured shape and mark the track seen."""
        _, _, r1, r2, _ = meas
        track.r1, track.r2 = r1, r2
        track.measured = meas
        track.age += 1
        track.missed = 0
        track.seen_now = True
        track.measured_stamp = self._now

    def _start(self, meas: tuple, points: np.ndarray | None = None,
               fragment: bool = False) -> None:
        cx, cy, r1, r2, theta = meas
        self._tracks.append(_TrackState(self._next_id, new_filter(cx, cy, theta, self.config),
                                        r1, r2, meas, points=points,
                                        measured_stamp=self._now, registered_stamp=self._now,
                                        fragment=fragment))
        self._next_id += 1

    def _output(self, stamp: float) -> list[Track]:
        out = []
        self.held_back = 0
        for track in self._tracks:
            if not (track.seen_now or self.config.publish_missed):
                continue
            if track.fragment and track.age < self.config.confirm_frames:
                self.held_back += 1     # counted (FrameStats.n_held_back, /diagnostics)
                continue        # a piece of a tracked obstacle, not confirmed yet
            x = track.kf.x
            p = track.kf.P
            # The shape is the measured ellipse (it covers this frame's points); a coasting
            # track shows its prediction.
            cx, cy, r1, r2, theta = track.measured if track.seen_now else \
                (x[0], x[1], track.r1, track.r2, x[2])
            out.append(Track(id=track.id, stamp=stamp, cx=float(cx), cy=float(cy),
                             r1=float(r1), r2=float(r2),
                             theta=wrap_angle_pi(float(theta)), vx=float(x[3]),
                             vy=float(x[4]), omega=float(x[5]), var_vx=float(p[3, 3]),
                             var_vy=float(p[4, 4]), var_omega=float(p[5, 5]), age=track.age))
        return sorted(out, key=lambda t: t.id)
