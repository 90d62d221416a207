"""
Tests of the shadow continuation of thin tracks and of the absorbed pieces (issue 16).

The scenes are ray-cast with the sim lidar (360 beams, 1 cm noise) at 5 Hz from a sensor at
the origin and run through the pipeline with ``config/perception_lidar.yaml``.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

from ellipsoid_common.ellipse import Ellipse
from ellipsoid_perception.absorption import absorb_pieces, piece_owners
from ellipsoid_perception.association import AssociationConfig
from ellipsoid_perception.config import PerceptionConfig
from ellipsoid_perception.pipeline import EllipsoidPerception
from ellipsoid_perception.track_continuation import continuation_owners, ContinuationConfig
from ellipsoid_tools.tracking_metrics import match_tracks
import numpy as np
import pytest
from sim_world.sensing import Lidar, LidarConfig

LIDAR_YAML = Path(__file__).resolve().parents[1] / 'config' / 'perception_lidar.yaml'
RATE_HZ = 5.0
FRAMES = 20
WALL, WALKER = 1, 2
SPACING_RAD = np.radians(1.0)


def box(cx: float, cy: float, width: float, height: float) -> np.ndarray:
    """Return the corners of an axis-aligned box [m]."""
    return np.array([[cx - width / 2, cy - height / 2], [cx + width / 2, cy - height / 2],
                     [cx + width / 2, cy + height / 2], [cx - width / 2, cy + height / 2]])


def wall_and_walker(walker_y: float):
    """Return a scene: a 6 m wall at y = 3 m and a 0.3 m box walking along x at 1 m/s."""
    def scene(t: float) -> list[tuple[int, np.ndarray]]:
        return [(WALL, box(0.0, 3.05, 6.0, 0.1)), (WALKER, box(-2.0 + t, walker_y, 0.3, 0.3))]
    return scene


def lidar_config(max_gap_m: float, absorb_min_share: float = 0.0) -> PerceptionConfig:
    """Return perception_lidar.yaml with the continuation gap and the absorption share set."""
    config = PerceptionConfig.from_yaml(LIDAR_YAML)
    segmentation = dataclasses.replace(config.segmentation, continuation=dataclasses.replace(
        config.segmentation.continuation, max_gap_m=max_gap_m))
    tracker = dataclasses.replace(config.tracker, association=dataclasses.replace(
        config.tracker.association, absorb_min_share=absorb_min_share))
    return dataclasses.replace(config, segmentation=segmentation, tracker=tracker)


def run_scene(config: PerceptionConfig, scene, seed: int, frames: int = FRAMES
              ) -> tuple[dict, int]:
    """Return each object's track ids over the frames and how many tracks held two objects."""
    perception = EllipsoidPerception(config)
    lidar = Lidar(LidarConfig(beams=360, range_noise_std_m=0.01))
    rng = np.random.default_rng(seed)
    ids: dict[int, set[int]] = {}
    glued = 0
    for k in range(frames):
        stamp = k / RATE_HZ
        scan = lidar.scan([0.0, 0.0], scene(stamp), rng)
        tracks = perception.update(scan.points, stamp, sensor_origin=[0.0, 0.0])
        owner = np.asarray(scan.point_obstacle_ids, dtype=int)
        matched, inside = match_tracks(tracks, scan.points, owner)
        for track, obj, row in zip(tracks, matched, inside):
            ids.setdefault(obj, set()).add(track.id)
            glued += int(np.unique(owner[row]).size > 1)
    return ids, glued


@pytest.mark.parametrize('seed', [0, 1])
def test_a_wall_cut_by_a_passing_occluder_keeps_its_one_id(seed):
    ids, glued = run_scene(lidar_config(max_gap_m=3.0), wall_and_walker(1.5), seed)
    assert len(ids[WALL]) == 1
    assert len(ids[WALKER]) == 1
    assert glued == 0


def test_without_the_continuation_the_piece_behind_the_occluder_is_a_new_track():
    ids, _ = run_scene(lidar_config(max_gap_m=0.0), wall_and_walker(1.5), 0)
    assert len(ids[WALL]) == 2


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_a_person_walking_a_quarter_metre_before_a_wall_stays_a_separate_track(seed):
    # The walker's face is 0.25 m before the wall's: both rules on, never one ellipse.
    ids, glued = run_scene(lidar_config(max_gap_m=3.0, absorb_min_share=0.5),
                           wall_and_walker(2.6), seed)
    assert glued == 0
    assert len(ids[WALKER]) == 1
    assert -1 not in ids             # every ellipse is on an object


def turning_plus(omega_rps: float = 0.3):
    """Return a scene: a plus of two 2 m bars centred 3 m ahead, turning at ``omega_rps``."""
    def scene(t: float) -> list[tuple[int, np.ndarray]]:
        bars = []
        for angle in (omega_rps * t, omega_rps * t + np.pi / 2):
            c, s = np.cos(angle), np.sin(angle)
            bars.append((WALL, box(0.0, 0.0, 2.0, 0.1) @ np.array([[c, s], [-s, c]])
                         + [0.0, 3.0]))
        return bars
    return scene


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_a_turning_plus_keeps_its_two_ids_while_its_arms_hide_each_other(seed):
    # The near bar hides the middle of the far one: the mixture cuts that bar in two, and
    # the half its track did not take is absorbed (its points are on the track's last ones).
    frames = 15
    ids, _ = run_scene(lidar_config(max_gap_m=3.0, absorb_min_share=0.5), turning_plus(),
                       seed, frames)
    assert len(ids[WALL]) == 2
    without, _ = run_scene(lidar_config(max_gap_m=3.0), turning_plus(), seed, frames)
    assert len(without[WALL]) >= 3


def wall_track() -> Ellipse:
    """Return a wall track's predicted ellipse: x in [-1, 1] m at y = 3 m."""
    return Ellipse(0.0, 3.0, 0.05, 1.0, 0.0)


def line_points(x_from: float, x_to: float, y: float) -> np.ndarray:
    """Return returns [m] on y = ``y`` at one per degree of bearing from the origin."""
    bearings = np.arctan2(y, np.array([x_from, x_to]))
    angles = np.arange(min(bearings), max(bearings), SPACING_RAD)
    return np.column_stack((y / np.tan(angles), np.full(angles.size, y)))


def owners_of(frame: list[np.ndarray], config: ContinuationConfig) -> np.ndarray:
    """Return continuation_owners of the frame's pieces (each its own segment)."""
    points = np.vstack(frame)
    segments = np.repeat(np.arange(len(frame)), [p.shape[0] for p in frame])
    return continuation_owners(points, segments, np.ones(len(frame), dtype=bool),
                               [wall_track()], np.zeros(2), SPACING_RAD, config)


def test_a_piece_on_the_line_behind_a_shadow_continues_the_track_but_not_across_a_gap():
    config = ContinuationConfig(max_gap_m=3.0)
    seen = line_points(-1.0, 1.0, 3.0)
    piece = line_points(1.6, 2.2, 3.0)
    occluder = line_points(0.48, 0.82, 1.5)     # hides x in [0.96, 1.64] of the wall
    assert owners_of([seen, piece, occluder], config)[1] == 0
    # The same piece with the gap seen through (nothing there, the beams go on to 6 m).
    beyond = line_points(1.9, 3.3, 6.0)    # returns at the gap's bearings, farther than the line
    assert owners_of([seen, piece, beyond], config)[1] == -1
    # Off the line by 0.25 m (a person before the wall's continuation): not the wall.
    assert owners_of([seen, line_points(1.6, 2.2, 2.75), occluder], config)[1] == -1
    assert owners_of([seen, piece, occluder], ContinuationConfig(max_gap_m=0.0))[1] == -1


def test_a_left_over_piece_on_a_matched_tracks_points_joins_only_within_its_segment():
    overlap = np.array([[0.9, 0.8, 0.0]])          # track 0 matched measurement 0
    assert piece_owners(overlap, [(0, 0)], None, 0.5) == {}        # not segmented
    assert piece_owners(overlap, [(0, 0)], [0, 0, 1], 0.5) == {1: 0}
    assert piece_owners(overlap, [(0, 0)], [0, 1, 1], 0.5) == {}   # a beam gap between
    assert piece_owners(overlap, [(0, 0)], [0, 0, 1], 0.0) == {}   # off


def test_an_absorbed_piece_is_covered_and_a_piece_that_grows_the_track_is_not_absorbed():
    main = np.column_stack((np.linspace(-1.0, 1.0, 21), np.full(21, 3.0)))
    piece = np.column_stack((np.linspace(1.1, 1.4, 4), np.full(4, 3.0)))
    far = np.column_stack((np.linspace(2.0, 2.6, 7), np.full(7, 3.0)))
    config = AssociationConfig(absorb_min_share=0.5, absorb_max_growth_m=0.5)
    measurements = [(0.0, 3.0, 0.05, 1.0, 0.0), (1.25, 3.0, 0.05, 0.15, 0.0)]
    out, sets, absorbed = absorb_pieces(measurements, [main, piece], [(0, 0)],
                                        np.array([[1.0, 1.0]]), {0: (0.05, 1.0)}, [0, 0], config)
    assert absorbed == {1}
    cx, cy, r1, r2, theta = out[0]
    level = Ellipse(cx, cy, r1, r2, theta)
    assert np.all(level.contains(sets[0]))
    assert sets[0].shape[0] == 25 and r2 <= 1.5
    out, _, absorbed = absorb_pieces([measurements[0], (2.3, 3.0, 0.05, 0.3, 0.0)],
                                     [main, far], [(0, 0)], np.array([[1.0, 1.0]]),
                                     {0: (0.05, 1.0)}, [0, 0], config)
    assert absorbed == set() and out[0] == measurements[0]
