"""
sim_world_node in this process: in lockstep an answer or a command ticks the episode at once.

The tick is the timer's own (``_on_timer``); these tests replace it by a counter and drive the
callbacks directly, so no DDS, no spinning and no timing is involved.
"""
from ellipsoid_common.track import Track
from ellipsoid_nav.ellipse_array import encode_tracks
from ellipsoid_nav.nav_conversions import force_to_wrench_stamped, seconds_to_stamp
from ellipsoid_nav.sim_world_node import SimWorldNode
import pytest
import rclpy
from sim_world.episode import RUNNING, WAITING


@pytest.fixture
def sim_node(request):
    """Yield a SimWorldNode with the given lockstep flag and its ``_on_timer`` counted."""
    rclpy.init(args=['--ros-args', '-p', f'lockstep:={request.param}',
                     '-p', 'ready_topic:=/ellipses', '-p', 'scenario:=map-4'])
    node = SimWorldNode()
    ticks = []
    node._on_timer = lambda: ticks.append(node.episode.phase)
    yield node, ticks
    node.destroy_node()
    rclpy.try_shutdown()


def _answer() -> object:
    return encode_tracks([Track(id=1, cx=0.0, cy=0.0, r1=0.5, r2=1.0, theta=0.0, stamp=0.0)])


@pytest.mark.parametrize('sim_node', ['true'], indirect=True)
def test_in_lockstep_an_answer_and_a_command_tick_the_running_episode(sim_node):
    node, ticks = sim_node
    node._on_ready_message(_answer())
    node._on_force(force_to_wrench_stamped([1.0, 0.0], seconds_to_stamp(0.0), 'odom'))
    assert ticks == []                       # waiting: the timer alone runs the start
    assert node.episode.phase == WAITING
    node.episode.phase = RUNNING
    node._on_ready_message(_answer())
    node._on_force(force_to_wrench_stamped([1.0, 0.0], seconds_to_stamp(0.05), 'odom'))
    assert ticks == [RUNNING, RUNNING]


@pytest.mark.parametrize('sim_node', ['false'], indirect=True)
def test_a_free_run_leaves_the_ticks_to_its_timer(sim_node):
    node, ticks = sim_node
    node.episode.phase = RUNNING
    node._on_ready_message(_answer())
    node._on_force(force_to_wrench_stamped([1.0, 0.0], seconds_to_stamp(0.05), 'odom'))
    assert ticks == []
