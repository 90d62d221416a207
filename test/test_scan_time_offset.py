"""
The sensor time offset (``scan_time_offset_s``): late scan stamps corrected before everything.

Front end, config rules, ``ellipsoid-nav replay`` and the tracking benchmark's bag source; the
node is in test_perception_node.py. On the real Neato bag the -0.2 s offset puts each /scan
onto the driver's own /projected_stable_scan of the same beams.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

from ellipsoid_perception.config import PerceptionNodeConfig
from ellipsoid_perception.frontend import PerceptionFrontEnd, sensor_stamp
from ellipsoid_tools.replay import (add_arguments, options_from_args, ReplayOptions,
                                    scan_time_offset)
from ellipsoid_tools.tracking_sources import (bag_frames, NEATO_SCAN_TIME_OFFSET_S,
                                              scan_offset_errors)
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
LIDAR_CONFIG = ROOT / 'config' / 'perception_lidar.yaml'
BAG = ROOT.parent / 'shared' / 'realdata' / 'neato_person_follower'


class NullCore:
    """A core that returns no tracks."""

    def update(self, points_xy, stamp):
        return []

    def reset(self):
        pass


def test_the_offset_is_added_to_a_kept_stamp_but_not_to_a_receive_time():
    front = PerceptionFrontEnd(NullCore())
    assert front.frame_stamp(10.0, 50.0, -0.2) == pytest.approx((9.8, ''))
    assert front.frame_stamp(0.0, 51.0, -0.2) == (51.0, 'zero_stamp')
    assert front.frame_stamp(11.0, 52.0) == (11.0, '')
    assert sensor_stamp(3.0, 0.25) == pytest.approx(3.25)


@pytest.mark.parametrize('value', [1.5, -1.01, math.nan, math.inf])
def test_an_impossible_offset_is_refused(value):
    with pytest.raises(ValueError, match='scan_time_offset_s'):
        PerceptionNodeConfig(scan_time_offset_s=value).validate()


def test_replay_takes_the_offset_from_the_flag_else_from_the_config():
    assert PerceptionNodeConfig.from_yaml(LIDAR_CONFIG).scan_time_offset_s == 0.0
    options = ReplayOptions(bag='unused', config=str(LIDAR_CONFIG))
    assert scan_time_offset(options) == 0.0
    options.scan_time_offset_s = -0.2
    assert scan_time_offset(options) == pytest.approx(-0.2)
    options.scan_time_offset_s = 3.0
    with pytest.raises(ValueError, match='scan_time_offset_s'):
        scan_time_offset(options)


def test_the_replay_flag_is_checked_before_any_bag_is_read():
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(['bag', '--scan-topic', '/scan', '--scan-time-offset', '-0.2'])
    assert options_from_args(args).scan_time_offset_s == pytest.approx(-0.2)
    for value in ('5', 'nan'):
        args = parser.parse_args(['bag', '--scan-topic', '/scan', '--scan-time-offset', value])
        with pytest.raises(SystemExit, match='scan-time-offset'):
            options_from_args(args)


@pytest.mark.skipif(not BAG.is_dir(), reason=f'{BAG} not present')
def test_the_neato_offset_lands_each_scan_on_its_projected_cloud():
    raw = bag_frames(BAG, '/scan')
    corrected = bag_frames(BAG, '/scan', scan_time_offset_s=NEATO_SCAN_TIME_OFFSET_S)
    shifts = [c[0] - r[0] for c, r in zip(corrected, raw)]
    assert np.allclose(shifts, NEATO_SCAN_TIME_OFFSET_S, atol=1e-9)
    errors = scan_offset_errors(BAG, [0.0, NEATO_SCAN_TIME_OFFSET_S, -0.5])
    none, neato, far = (errors[k] for k in (0.0, NEATO_SCAN_TIME_OFFSET_S, -0.5))
    assert neato[0] < 0.5 * none[0] and neato[1] < 0.5 * none[1]   # median and p90 [m]
    assert neato[1] < far[1]            # a minimum, not just "earlier is better"
