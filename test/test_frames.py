"""
Frames (issue 14): a cloud's frame is placed with its transform at the stamp, never guessed.

- the tf path (``tf_lookup.TfLookup``) driven by a stand-in for ``tf2_ros.Buffer`` that
  implements the calls the node uses and raises tf2's exception types (stand-in classes of the
  same names when tf2_ros is not installed, as here);
- the odometry path: odometry plus the static ``sensor_frames`` / ``sensor_poses``
  parameters; an unknown frame gives 0 clouds used and is counted on ``/diagnostics``;
- the simulator's laser 0.1 m ahead of base_link: its scan and its sensor-frame cloud put the
  points within 1 mm of where the fixed-frame (base_link-sensor) cloud puts them;
- replay's static poses: ``--sensor-pose``, ``/tf_static``, then the config; nothing else: a
  bag of laser-frame clouds replays to the ellipses of the same run's fixed-frame clouds;
- the sim's ``/tf`` and ``/tf_static`` (stand-in broadcasters: tf2_ros is not installed here).
"""
from __future__ import annotations

import math
from pathlib import Path

from builtin_interfaces.msg import Time
from ellipsoid_nav.bag import BagWriter
from ellipsoid_nav.nav_conversions import seconds_to_stamp, state_to_odometry
from ellipsoid_nav.perception_node import PerceptionNode
from ellipsoid_nav.sensor_conversions import (cloud_to_xy, ranges_to_scan, scan_to_xy,
                                              xy_to_cloud)
from ellipsoid_nav.tf_broadcast import SimFrames
from ellipsoid_nav.tf_lookup import make_lookup, OdometryLookup, tf_reason, TfLookup
from ellipsoid_perception.config import PerceptionNodeConfig
from ellipsoid_perception.frontend import FrameResult, PerceptionFrontEnd, Rejection
from ellipsoid_tools.replay import replay_bag, ReplayOptions
from ellipsoid_tools.replay_inputs import sensor_offsets
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
import numpy as np
from numpy.testing import assert_allclose
import pytest
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from sim_world.config import SimConfig
from sim_world.scenario import load_scenario
from sim_world.world import SimWorld
from test_perception_node import Harness, mark, tracks_since, two_bars, wait_for

try:
    from tf2_ros import (ConnectivityException, ExtrapolationException, LookupException,
                         TransformException)
except ImportError:   # tf2_ros is not installed here: stand-ins with tf2's names
    class TransformException(Exception):
        """Stand-in for ``tf2.TransformException``."""

    class LookupException(TransformException):
        """Stand-in for ``tf2.LookupException``."""

    class ConnectivityException(TransformException):
        """Stand-in for ``tf2.ConnectivityException``."""

    class ExtrapolationException(TransformException):
        """Stand-in for ``tf2.ExtrapolationException``."""

LASER_POSE = (10.0, -2.0, math.pi / 2)    # laser in odom (stand-in tf tree)
CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'perception.yaml'
MM = 1e-3


class StandInBuffer:
    """
    What the node calls of ``tf2_ros.Buffer``: ``lookup_transform`` and ``can_transform``.

    ``transforms`` maps ``(target, source)`` to a planar pose valid up to ``latest_s``; frames
    not in it raise ``LookupException``, later stamps ``ExtrapolationException``, and two known
    frames without a transform between them ``ConnectivityException``, as tf2 does.
    """

    def __init__(self, transforms: dict[tuple[str, str], tuple[float, float, float]],
                 latest_s: float = math.inf) -> None:
        self.transforms = transforms
        self.latest_s = latest_s
        self.calls: list[tuple[str, str, float, float]] = []

    def _find(self, target: str, source: str, stamp_s: float) -> tuple[float, float, float]:
        known = {frame for pair in self.transforms for frame in pair}
        for frame in (target, source):
            if frame not in known:
                raise LookupException(f'"{frame}" passed to lookupTransform argument does '
                                      f'not exist.')
        if (target, source) not in self.transforms:
            raise ConnectivityException(f'{target} and {source} are not connected')
        if stamp_s > self.latest_s:
            raise ExtrapolationException(f'requested {stamp_s}, latest {self.latest_s}')
        return self.transforms[(target, source)]

    def can_transform(self, target, source, time, timeout=Duration()) -> bool:
        """Return whether ``lookup_transform`` would succeed."""
        try:
            self._find(target, source, time.nanoseconds * 1e-9)
        except TransformException:
            return False
        return True

    def lookup_transform(self, target, source, time, timeout=Duration()) -> TransformStamped:
        """Return the transform of ``source`` in ``target`` at ``time`` (rclpy Time)."""
        stamp_s = time.nanoseconds * 1e-9
        self.calls.append((target, source, stamp_s, timeout.nanoseconds * 1e-9))
        x, y, yaw = self._find(target, source, stamp_s)
        msg = TransformStamped()
        msg.header.frame_id, msg.child_frame_id = target, source
        msg.header.stamp = time.to_msg()
        msg.transform.translation.x, msg.transform.translation.y = x, y
        msg.transform.rotation.z, msg.transform.rotation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        return msg


class NullCore:
    """A core that keeps the points it is given and finds no tracks."""

    def __init__(self) -> None:
        self.frames: list[np.ndarray] = []

    def update(self, points_xy: np.ndarray, stamp: float) -> list:
        self.frames.append(points_xy)
        return []

    def reset(self) -> None:
        pass


# ---------------------------------------------------------------- the tf path (unit)
def test_tf_lookup_reads_the_buffer_at_the_stamp_and_maps_tf_errors():
    buffer = StandInBuffer({('odom', 'laser'): LASER_POSE, ('map', 'gps'): (0.0, 0.0, 0.0)},
                           latest_s=200.0)
    lookup = TfLookup(buffer, timeout_s=0.05)
    assert_allclose(lookup.lookup('odom', 'laser', 123.25), LASER_POSE, atol=1e-12)
    assert buffer.calls[-1] == ('odom', 'laser', pytest.approx(123.25, abs=1e-9),
                                pytest.approx(0.05))   # at the message stamp
    for source, stamp_s, reason in [('camera', 1.0, 'unknown_frame'),
                                    ('gps', 1.0, 'tf_connectivity'),
                                    ('laser', 201.0, 'tf_extrapolation')]:
        found = lookup.lookup('odom', source, stamp_s)
        assert isinstance(found, Rejection) and found.reason == reason, found
    assert tf_reason(TransformException('x')) == 'tf_error'
    assert tf_reason(ValueError('x')) == 'tf_error'


def test_front_end_uses_the_resolver_only_for_frames_it_cannot_use_as_they_are():
    buffer = StandInBuffer({('odom', 'laser'): LASER_POSE})
    front = PerceptionFrontEnd(NullCore())
    resolve, name = make_lookup(None, PerceptionNodeConfig(), front, buffer)
    assert name == 'tf'
    points = np.array([[1.0, 0.0], [0.0, 2.0]])
    assert_allclose(front.place(1.0, 'laser', points, resolve), [[10.0, -1.0], [8.0, -2.0]],
                    atol=1e-12)
    assert front.place(1.0, 'odom', points, resolve) is points
    assert front.place(1.0, '', points, resolve).reason == 'frame_id'
    assert len(buffer.calls) == 1                       # fixed frame and '' never looked up
    assert front.place(1.0, 'camera', points, resolve).reason == 'unknown_frame'
    # The tf path asks tf2 for the robot frame too (odometry is not used; this tree has none).
    assert front.place(1.0, 'base_link', points, resolve).reason == 'unknown_frame'


def test_frame_source_picks_the_odometry_path_without_tf2_and_never_falls_back():
    front = PerceptionFrontEnd(NullCore())
    _, name = make_lookup(None, PerceptionNodeConfig(frame_source='odometry'), front,
                          StandInBuffer({}))
    assert name == 'odometry'
    try:
        import tf2_ros  # noqa: F401
    except ImportError:
        _, name = make_lookup(None, PerceptionNodeConfig(), front)
        assert name == 'odometry'                       # 'auto' here: no tf2_ros
        with pytest.raises(RuntimeError, match="frame_source 'tf' needs tf2_ros"):
            make_lookup(None, PerceptionNodeConfig(frame_source='tf'), front)


# ---------------------------------------------------------------- the odometry path (unit)
def test_odometry_path_knows_fixed_robot_and_sensor_frames_only():
    settings = PerceptionNodeConfig(sensor_frames=['laser'], sensor_poses=[0.1, 0.0, 0.0])
    assert settings.static_poses() == {'laser': (0.1, 0.0, 0.0)}
    front = PerceptionFrontEnd(NullCore(), sensor_offsets=settings.static_poses())
    lookup = OdometryLookup(front)
    assert front.add_pose(1.0, 'odom', (2.0, 3.0, 0.0), 'base_link') is False
    assert front.add_pose(1.1, 'odom', (2.0, 3.0, 0.0), 'base_footprint').reason == \
        'odom_child_frame'
    assert lookup.lookup('odom', 'base_link', 1.0) == (2.0, 3.0, 0.0)
    assert_allclose(lookup.lookup('odom', 'laser', 1.0), (2.1, 3.0, 0.0), atol=1e-12)
    unknown = lookup.lookup('odom', 'camera', 1.0)
    assert unknown.reason == 'unknown_frame' and 'laser' in unknown.detail
    assert lookup.lookup('map', 'laser', 1.0).reason == 'unknown_frame'
    result = front.process(1.0, 'camera', np.ones((5, 2)))
    assert isinstance(result, Rejection) and result.reason == 'unknown_frame'
    assert front.core.frames == []                      # 0 clouds used


@pytest.mark.parametrize('flat, match', [
    ({'sensor_frames': ['laser'], 'sensor_poses': [0.1, 0.0]}, '3 values'),
    ({'sensor_frames': ['laser', 'laser'], 'sensor_poses': [0.0] * 6}, 'distinct'),
    ({'sensor_frames': [''], 'sensor_poses': [0.0] * 3}, 'distinct'),
    ({'sensor_frames': ['base_link'], 'sensor_poses': [0.0] * 3}, 'must differ'),
    ({'base_frame': 'odom'}, 'must differ')])
def test_sensor_frame_settings_are_checked(flat, match):
    from ellipsoid_common.config_io import from_flat
    with pytest.raises(ValueError, match=match):
        from_flat(PerceptionNodeConfig, flat)


# ---------------------------------------------------------------- the nodes
# One node at a time (function-scoped fixtures): two would both publish /ellipses.
def _diagnostics(h: Harness) -> dict[str, str]:
    with h.lock:
        if not h.diagnostics:
            return {}
        return {kv.key: kv.value for kv in h.diagnostics[-1].status[0].values}


def _start(h: Harness) -> Harness:
    assert wait_for(lambda: (h.cloud_pub.get_subscription_count() >= 1
                             and h.odom_pub.get_subscription_count() >= 1
                             and h.node.ellipses_pub.get_subscription_count() >= 1),
                    timeout=15.0), 'discovery did not complete'
    return h


@pytest.fixture
def odometry_node():
    h = Harness(overrides=[Parameter('sensor_frames', value=['laser']),
                           Parameter('sensor_poses', value=[0.1, 0.0, 0.0])])
    try:
        yield _start(h)
    finally:
        h.close()


@pytest.fixture
def tf_node():
    buffer = StandInBuffer({('odom', 'laser'): LASER_POSE})
    h = Harness(tf_buffer=buffer)
    h.buffer = buffer
    try:
        yield _start(h)
    finally:
        h.close()


def _odometry(h: Harness, stamp, x: float = 0.0) -> Odometry:
    odom = Odometry(child_frame_id='base_link')
    odom.header.frame_id, odom.header.stamp = 'odom', stamp
    odom.pose.pose.position.x = x
    odom.pose.pose.orientation.w = 1.0
    return odom


def _centres(h: Harness, frame: str, with_odometry: bool) -> list[tuple[float, float]]:
    found: dict = {}

    def publish() -> None:
        stamp = h.clock.tick()
        if with_odometry:
            h.odom_pub.publish(_odometry(h, stamp, x=1.0))
            wait_for(lambda: False, timeout=0.05)     # the odometry (reliable) arrives first
        h.cloud_pub.publish(xy_to_cloud(two_bars(), frame, stamp))

    start = mark(h)

    def two() -> bool:
        tracks = tracks_since(h, start)
        if tracks is not None and len(tracks) == 2:
            found['tracks'] = tracks
            return True
        return False

    assert wait_for(two, action=publish, period=0.3)
    return sorted(((t.cx, t.cy) for t in found['tracks']), key=lambda c: (c[1], c[0]))


def test_node_places_a_sensor_frame_with_odometry_and_its_parameter_pose(odometry_node):
    h = odometry_node
    assert h.node.settings.static_poses() == {'laser': (0.1, 0.0, 0.0)}
    centres = _centres(h, 'laser', with_odometry=True)
    # laser (+-3, 0) at 0.1 m ahead of base_link, base_link at x = 1.
    assert_allclose(sorted(c[0] for c in centres), [-1.9, 4.1], atol=0.3)
    assert _diagnostics(h).get('frame_source', 'odometry') == 'odometry'


def test_unknown_frame_uses_no_cloud_and_is_counted_on_diagnostics(odometry_node):
    h = odometry_node
    node: PerceptionNode = h.node

    def publish() -> None:
        stamp = h.clock.tick()
        h.odom_pub.publish(_odometry(h, stamp))
        h.cloud_pub.publish(xy_to_cloud(two_bars(), 'camera_link', stamp))

    # Once one is rejected, every earlier cloud is done (one processing callback, in order).
    assert wait_for(lambda: node.health.rejected['unknown_frame'] >= 1, action=publish)
    frames_before = node.health.frames_processed
    assert wait_for(lambda: int(_diagnostics(h).get('rejected.unknown_frame', 0)) >= 4,
                    action=publish, period=0.2), _diagnostics(h)
    assert node.health.frames_processed == frames_before     # 0 clouds used
    assert _diagnostics(h)['frame_source'] == 'odometry'


def test_node_places_clouds_through_the_tf_buffer(tf_node):
    h = tf_node
    centres = _centres(h, 'laser', with_odometry=False)       # no odometry on the tf path
    # laser (+-3, 0) rotated by +90 deg and shifted by (10, -2): (10, -5) and (10, 1).
    assert_allclose(centres, [(10.0, -5.0), (10.0, 1.0)], atol=0.3)
    target, source, _, timeout_s = h.buffer.calls[-1]
    assert (target, source, timeout_s) == ('odom', 'laser', 0.0)
    health = h.node.health

    def publish() -> None:
        h.cloud_pub.publish(xy_to_cloud(two_bars(), 'base_link', h.clock.tick()))

    assert wait_for(lambda: health.rejected['unknown_frame'] >= 1, action=publish)
    frames_before = health.frames_processed
    assert wait_for(lambda: int(_diagnostics(h).get('rejected.unknown_frame', 0)) >= 3,
                    action=publish, period=0.2), _diagnostics(h)
    assert health.frames_processed == frames_before          # 0 clouds used
    assert _diagnostics(h)['frame_source'] == 'tf'


# ---------------------------------------------------------------- the simulator's laser
def _sim(sensing: str, **fields) -> SimWorld:
    config = SimConfig(scenario='map-3', sensing_mode=sensing, **fields)
    config.validate()
    return SimWorld(load_scenario('map-3'), config)


def _placed(front: PerceptionFrontEnd, obs, frame: str, points: np.ndarray) -> np.ndarray:
    assert front.add_pose(obs.t, 'odom', (*obs.state[:2], 0.0), 'base_link') in (True, False)
    result = front.process(obs.t, frame, points)
    assert isinstance(result, FrameResult), result
    return front.core.frames[-1]


def test_laser_ahead_casts_from_the_sensor_and_lands_within_a_millimetre():
    ahead = _sim('lidar', sensor_frame='laser', sensor_offset_x_m=0.1, cloud_frame='sensor')
    centred = _sim('lidar')
    obs, obs0 = ahead.observe(), centred.observe()
    assert obs.sensor_pose == pytest.approx((obs.state[0] + 0.1, obs.state[1], 0.0))
    # The beams start at the sensor: every return is its range away from the sensor origin.
    finite = np.isfinite(obs.scan.ranges)
    assert_allclose(np.hypot(*(obs.points - obs.sensor_pose[:2]).T), obs.scan.ranges[finite],
                    atol=1e-9)
    assert not np.allclose(obs.scan.ranges, obs0.scan.ranges, equal_nan=True)
    front = PerceptionFrontEnd(NullCore(), sensor_offsets={'laser': (0.1, 0.0, 0.0)})
    scan = obs.scan
    msg = ranges_to_scan(scan.ranges, scan.angle_min, scan.angle_increment, scan.range_min,
                         scan.range_max, 'laser', obs.t)
    assert_allclose(_placed(front, obs, 'laser', scan_to_xy(msg)), obs.points, atol=MM)
    cloud = cloud_to_xy(xy_to_cloud(obs.cloud_points, ahead.config.cloud_frame_id, obs.t))
    assert ahead.config.cloud_frame_id == 'laser'
    front.replace_core(NullCore())
    assert_allclose(_placed(front, obs, 'laser', cloud), obs.points, atol=MM)


def test_map_sensing_cloud_in_the_laser_frame_matches_the_fixed_frame_cloud():
    ahead = _sim('map', sensor_frame='laser', sensor_offset_x_m=0.1, cloud_frame='sensor')
    fixed = _sim('map')
    obs, reference = ahead.observe(), fixed.observe()
    front = PerceptionFrontEnd(NullCore(), sensor_offsets={'laser': (0.1, 0.0, 0.0)})
    cloud = cloud_to_xy(xy_to_cloud(obs.cloud_points, 'laser', obs.t))
    assert_allclose(_placed(front, obs, 'laser', cloud), reference.points, atol=MM)
    assert fixed.config.cloud_frame_id == 'odom' and reference.cloud_points is reference.points


@pytest.mark.parametrize('fields, match', [
    ({'sensor_offset_x_m': 0.1}, 'needs a sensor_frame other than vehicle_frame'),
    ({'sensor_frame': 'odom'}, 'not the fixed_frame')])
def test_sim_sensor_frame_rules(fields, match):
    with pytest.raises(ValueError, match=match):
        SimConfig(**fields).validate()


# ---------------------------------------------------------------- replay's static poses
def test_replay_static_poses_come_from_the_flag_tf_static_or_the_config_only():
    tree = {'laser': ('base_link', (0.2, 0.0, math.pi))}
    configured = {'sonar': (0.0, 0.3, 0.0)}
    offsets = sensor_offsets(['laser', 'sonar', 'camera', 'base_link'], 'base_link', tree,
                             None, configured)
    assert offsets == {'laser': (0.2, 0.0, math.pi), 'sonar': (0.0, 0.3, 0.0),
                       'base_link': (0.0, 0.0, 0.0)}   # camera: unknown, left out
    assert sensor_offsets(['camera'], '', {}, (1.0, 2.0, 0.0)) == {'camera': (1.0, 2.0, 0.0)}


# ---------------------------------------------------------------- the sim's tf
class Recorder:
    """Stand-in for a tf2 broadcaster: keeps what ``sendTransform`` got."""

    def __init__(self) -> None:
        self.sent: list[TransformStamped] = []

    def sendTransform(self, transform: TransformStamped) -> None:  # noqa: N802 - tf2's name
        self.sent.append(transform)


def test_sim_sends_its_vehicle_and_sensor_frames_to_tf_broadcasters():
    config = SimConfig(sensor_frame='laser', sensor_offset_x_m=0.1)
    dynamic, static = Recorder(), Recorder()
    frames = SimFrames(None, config, (dynamic, static))
    (laser,) = static.sent
    assert (laser.header.frame_id, laser.child_frame_id) == ('base_link', 'laser')
    assert laser.transform.translation.x == pytest.approx(0.1)
    frames.publish(np.array([1.5, -2.0, 0.3, 0.0]), 0.0, seconds_to_stamp(12.5))
    (odom,) = dynamic.sent
    assert (odom.header.frame_id, odom.child_frame_id) == ('odom', 'base_link')
    assert (odom.transform.translation.x, odom.transform.translation.y) == (1.5, -2.0)
    assert odom.header.stamp == seconds_to_stamp(12.5) and odom.transform.rotation.w == 1.0
    # Through the tf path, the sensor cloud lands where the odometry path puts it.
    buffer = StandInBuffer({('odom', 'laser'): (1.6, -2.0, 0.0)})
    assert_allclose(TfLookup(buffer).lookup('odom', 'laser', 12.5), (1.6, -2.0, 0.0))
    static.sent.clear()
    SimFrames(None, SimConfig(), (dynamic, static))
    assert static.sent == []                 # the sensor at base_link: no static transform
    assert SimFrames(None, SimConfig(), (None, None)).publish([0.0, 0.0], 0.0, Time()) is None


# ---------------------------------------------------------------- a laser bag replays
def _write_sim_bag(path, cloud_frame: str, n_frames: int = 8) -> None:
    fields = {'sensor_frame': 'laser', 'sensor_offset_x_m': 0.1, 'cloud_frame': cloud_frame}
    world = _sim('lidar', **fields)
    with BagWriter(path, flush_every_s=None) as writer:
        for _ in range(n_frames):
            obs = world.step(np.zeros(2))
            stamp = seconds_to_stamp(100.0 + obs.t)
            log_ns = int(round((100.0 + obs.t) * 1e9))
            writer.write_message('/odom', state_to_odometry(obs.state, stamp, 'odom',
                                                            'base_link'), log_ns)
            writer.write_message('/obstacles/points', xy_to_cloud(
                obs.cloud_points, world.config.cloud_frame_id, stamp), log_ns + 1)


def test_a_laser_frame_bag_replays_like_the_fixed_frame_bag(tmp_path):
    _write_sim_bag(tmp_path / 'laser', 'sensor')
    _write_sim_bag(tmp_path / 'fixed', 'fixed')
    config = tmp_path / 'perception_laser.yaml'
    config.write_text(CONFIG.read_text() + '    sensor_frames: [laser]\n'
                      '    sensor_poses: [0.1, 0.0, 0.0]\n')

    def replay(bag: str, **options) -> tuple:
        result = replay_bag(ReplayOptions(bag=str(tmp_path / bag), quiet=True, **options))
        return result, [[(t.id, t.cx, t.cy, t.r1, t.r2) for t in f.tracks]
                        for f in result.frames]

    reference, expected = replay('fixed')
    assert len(expected) == 8 and any(expected)
    for options in ({'config': str(config)}, {'sensor_pose': (0.1, 0.0, 0.0)}):
        result, got = replay('laser', **options)
        assert result.skipped == {} and len(got) == len(expected), options
        for frame, frame_expected in zip(got, expected):
            assert_allclose(frame, frame_expected, atol=MM)
    result, got = replay('laser')                 # no pose for 'laser' anywhere: never guessed
    assert got == [] and result.skipped == {'unknown_frame': 8}
