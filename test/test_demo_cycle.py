"""The lockstep cycle split of a demo bag (ellipsoid_tools/demo_cycle.py), on a written bag."""
from pathlib import Path

from ellipsoid_common.track import Track
from ellipsoid_nav.bag.writer import BagWriter
from ellipsoid_nav.ellipse_array import encode_tracks
from ellipsoid_nav.nav_conversions import force_to_wrench_stamped, seconds_to_stamp
from ellipsoid_nav.sensor_conversions import xy_to_cloud
from ellipsoid_tools.demo_cycle import cycle_stages, cycle_summary, STAGES
import numpy as np
from numpy.testing import assert_allclose
from rosgraph_msgs.msg import Clock

T0_NS = 1_000_000_000_000
DT_S = 0.05
# per frame the receive delays [ms] after its cloud: answer, clock, force; then the next cloud
STAGE_MS = [(30.0, 2.0, 25.0, 8.0), (40.0, 1.0, 20.0, 9.0), (35.0, 3.0, 60.0, 7.0),
            (31.0, 1.5, 22.0, 8.5)]


def _write_lockstep_bag(bag_dir: Path, drop_clock_of: int = -1) -> None:
    """Write frames 0..len(STAGE_MS) as a lockstep demo's recorder would log them."""
    points = np.zeros((3, 2))
    with BagWriter(bag_dir) as writer:
        now_ns = T0_NS
        for k, stages in enumerate(STAGE_MS + [(0.0, 0.0, 0.0, 0.0)]):
            stamp = seconds_to_stamp(k * DT_S)
            writer.write_message('/obstacles/points', xy_to_cloud(points, 'odom', stamp), now_ns)
            marks = now_ns + (np.cumsum(stages) * 1e6).astype(int)
            track = Track(id=1, cx=0.0, cy=0.0, r1=0.5, r2=1.0, theta=0.0, stamp=k * DT_S)
            writer.write_message('/ellipses', encode_tracks([track]), int(marks[0]))
            if k != drop_clock_of:
                writer.write_message('/clock', Clock(clock=stamp), int(marks[1]))
            writer.write_message('/cmd_force', force_to_wrench_stamped([0.0, 0.0], stamp, 'odom'),
                                 int(marks[2]))
            now_ns = int(marks[3])


def test_the_stages_are_the_receive_time_differences_and_sum_to_the_cycle(tmp_path):
    _write_lockstep_bag(tmp_path / 'bag')
    stages = cycle_stages(tmp_path / 'bag')
    expected = np.array(STAGE_MS[1:])         # frame 0 (held at start) is left out
    for k, name in enumerate(STAGES):
        assert_allclose(stages[name], expected[:, k], atol=1e-6)
    assert_allclose(stages['cycle'], expected.sum(axis=1), atol=1e-6)
    text = cycle_summary(tmp_path / 'bag')
    assert text.startswith('3 frames') and 'release 1.5 / ' in text


def test_a_frame_without_its_clock_is_left_out(tmp_path):
    _write_lockstep_bag(tmp_path / 'bag', drop_clock_of=2)
    stages = cycle_stages(tmp_path / 'bag')
    assert_allclose(stages['planner'], [STAGE_MS[1][2], STAGE_MS[3][2]], atol=1e-6)
