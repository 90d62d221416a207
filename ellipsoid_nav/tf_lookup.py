"""
Where a cloud's frame was at the cloud's stamp: its pose ``(x, y, yaw)`` in the fixed frame.

``perception_node`` moves every cloud or scan into the fixed frame with the transform at the
message stamp (DESIGN §5). Two sources implement :class:`FrameLookup`
(``lookup(target, source, stamp_s) -> (x, y, yaw) | Rejection``):

- :class:`TfLookup`: a ``tf2_ros.Buffer`` filled by a ``tf2_ros.TransformListener`` (any real
  Jazzy install): ``buffer.lookup_transform(target, source, time, timeout)``. tf2's
  exceptions become counted rejection reasons (``LookupException``: ``'unknown_frame'``, ...);
  they are matched by class name, so a stand-in Buffer raising its own classes of those names
  drives the same path in the tests, where tf2_ros is not installed;
- :class:`OdometryLookup`: the front end's odometry path (odometry pose nearest in time, plus
  the static sensor poses of the ``sensor_frames`` / ``sensor_poses`` parameters) where
  tf2_ros is not importable, as here.

Neither guesses: a frame they cannot place is rejected. The transform is planar: the
translation's x, y and the yaw of its rotation (a 2D cloud on a level robot).
:func:`make_lookup` picks the source from the ``frame_source`` setting.
"""
from __future__ import annotations

import math
from typing import Any, Protocol

from ellipsoid_nav.nav_conversions import quaternion_to_yaw
from ellipsoid_perception.config import PerceptionNodeConfig
from ellipsoid_perception.frontend import FrameResolver, PerceptionFrontEnd, Rejection
from ellipsoid_perception.poses import Pose
from rclpy.duration import Duration
from rclpy.time import Time

try:   # any real Jazzy install has tf2_ros; the PyPI rclpy used here does not
    import tf2_ros
except ImportError:   # pragma: no cover - depends on the install
    tf2_ros = None

TF2_AVAILABLE = tf2_ros is not None

# tf2 exception class name -> rejection reason (a subclass takes its first named base).
TF_REASONS = {
    'LookupException': 'unknown_frame',          # a frame tf has never heard of
    'ConnectivityException': 'tf_connectivity',  # both known, not in one tree
    'ExtrapolationException': 'tf_extrapolation',   # no transform at that stamp (yet)
    'InvalidArgumentException': 'tf_invalid',
    'TimeoutException': 'tf_timeout',
    'TransformException': 'tf_error',
}


class FrameLookup(Protocol):
    """Give the pose of ``source`` in ``target`` at ``stamp_s``, or why it is not known."""

    def lookup(self, target: str, source: str, stamp_s: float) -> Pose | Rejection:
        """Return ``(x [m], y [m], yaw [rad])`` of ``source`` in ``target`` or a rejection."""


def tf_reason(error: BaseException) -> str:
    """Return the rejection reason of a tf2 exception (``'tf_error'`` for any other)."""
    for cls in type(error).__mro__:
        if cls.__name__ in TF_REASONS:
            return TF_REASONS[cls.__name__]
    return 'tf_error'


def transform_pose(transform: Any) -> Pose | Rejection:
    """Return the planar pose of a ``geometry_msgs/Transform`` (a rejection if non-finite)."""
    t, q = transform.translation, transform.rotation
    pose = (float(t.x), float(t.y), quaternion_to_yaw(q))
    if not all(math.isfinite(v) for v in pose):
        return Rejection('tf_nonfinite', f'transform {pose}')
    return pose


class TfLookup:
    """
    Poses from a ``tf2_ros.Buffer`` (or anything with its ``lookup_transform``).

    :param buffer: the Buffer; ``lookup_transform(target, source, rclpy Time, rclpy Duration)``
        returns a ``TransformStamped`` or raises a tf2 exception.
    :param timeout_s: how long a lookup may wait for the transform [s].
    :param listener: the ``TransformListener`` filling ``buffer``, kept alive here.
    """

    def __init__(self, buffer: Any, timeout_s: float = 0.0, listener: Any = None) -> None:
        self.buffer = buffer
        self.timeout_s = timeout_s
        self.listener = listener

    def lookup(self, target: str, source: str, stamp_s: float) -> Pose | Rejection:
        """Return the pose of ``source`` in ``target`` at the message stamp ``stamp_s`` [s]."""
        stamp = Time(nanoseconds=round(stamp_s * 1e9))
        try:
            found = self.buffer.lookup_transform(target, source, stamp,
                                                 Duration(seconds=self.timeout_s))
        except Exception as error:  # noqa: BLE001 - tf2's errors share no importable base here
            return Rejection(tf_reason(error), f'{target!r} <- {source!r} at {stamp_s:.3f} s: '
                                               f'{type(error).__name__}: {error}', error)
        return transform_pose(found.transform)


class OdometryLookup:
    """Poses from the front end's odometry history and static sensor poses (no tf2)."""

    def __init__(self, front: PerceptionFrontEnd) -> None:
        self.front = front

    def lookup(self, target: str, source: str, stamp_s: float) -> Pose | Rejection:
        """Return the pose of ``source`` in the fixed frame ``target`` at ``stamp_s`` [s]."""
        if target != self.front.fixed_frame:
            return Rejection('unknown_frame', f'target {target!r} is not the fixed frame')
        return self.front.frame_pose(stamp_s, source)


def configure_front(front: PerceptionFrontEnd, settings: PerceptionNodeConfig
                    ) -> PerceptionFrontEnd:
    """Give ``front`` the frames and pose age of the node settings; return it."""
    front.fixed_frame = settings.fixed_frame
    front.max_pose_age_s = settings.odom_max_dt
    front.base_frame = settings.base_frame
    front.set_sensor_offsets(settings.static_poses())
    return front


def make_lookup(node: Any, settings: PerceptionNodeConfig, front: PerceptionFrontEnd,
                buffer: Any = None) -> tuple[FrameResolver, str]:
    """
    Return the front end's resolver for ``settings.frame_source`` and the source's name.

    The resolver looks frames up in ``front``'s fixed frame (read at each call: a parameter
    change applies at the next cloud); the name is ``'tf'`` or ``'odometry'``.

    :param node: the node a ``TransformListener`` subscribes ``/tf`` and ``/tf_static`` with.
    :param buffer: a Buffer to use instead of a new ``tf2_ros.Buffer`` (tests: a stand-in).
    :raises RuntimeError: ``frame_source`` is ``'tf'``, no buffer is given and tf2_ros is not
        importable (never a silent fallback to the odometry path).
    """
    lookup, name = _choose(node, settings, front, buffer)
    return (lambda stamp_s, frame: lookup.lookup(front.fixed_frame, frame, stamp_s)), name


def _choose(node: Any, settings: PerceptionNodeConfig, front: PerceptionFrontEnd,
            buffer: Any) -> tuple[FrameLookup, str]:
    """Return the lookup of :func:`make_lookup` and its name."""
    source = settings.frame_source
    if source == 'odometry' or (buffer is None and source == 'auto' and not TF2_AVAILABLE):
        return OdometryLookup(front), 'odometry'
    if buffer is not None:
        return TfLookup(buffer, settings.tf_timeout_s), 'tf'
    if not TF2_AVAILABLE:
        raise RuntimeError("frame_source 'tf' needs tf2_ros, which is not importable here: "
                           "use 'odometry' (with sensor_frames / sensor_poses) or 'auto'")
    buffer = tf2_ros.Buffer(node=node)
    return TfLookup(buffer, settings.tf_timeout_s, tf2_ros.TransformListener(buffer, node)), 'tf'
