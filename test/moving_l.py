"""Laser-like hits of an L moving along its long leg: the aperture case of the tracker tests."""
from __future__ import annotations

from ellipsoid_perception.config import TrackerConfig
from ellipsoid_perception.mvee import mvee
from ellipsoid_perception.tracking import Tracker
import numpy as np


def bar_then_l(speed_mps: float, rate_hz: float, bar_only_frames: int, frames: int,
               seed: int = 3) -> list[np.ndarray]:
    """
    Return ``frames`` frames of hits on an L moving along its long leg (x) at ``speed_mps``.

    The first ``bar_only_frames`` show the 1.6 m leg alone (its motion along itself cannot be
    seen: registrations read rest), then the short leg too, which pins it. Hits are drawn anew
    each frame (5 mm noise across the legs).
    """
    rng = np.random.default_rng(seed)
    out = []
    for k in range(frames):
        x0 = speed_mps * k / rate_hz
        leg = np.column_stack((rng.uniform(x0 - 0.8, x0 + 0.8, 40), rng.normal(0.0, 0.005, 40)))
        foot = np.column_stack((x0 - 0.8 + rng.normal(0.0, 0.005, 15),
                                rng.uniform(0.05, 0.8, 15)))
        out.append(leg if k < bar_only_frames else np.vstack((leg, foot)))
    return out


def vx_errors(config: TrackerConfig, frames: list[np.ndarray], speed_mps: float,
              rate_hz: float) -> np.ndarray:
    """Return |vx - ``speed_mps``| [m/s] of the one track a fresh tracker keeps, per frame."""
    tracker = Tracker(config)
    errors = []
    for k, points in enumerate(frames):
        tracks = tracker.update([mvee(points)], k / rate_hz, [points])
        assert len(tracks) == 1
        errors.append(abs(tracks[0].vx - speed_mps))
    return np.asarray(errors)
