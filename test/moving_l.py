"""Laser-like hits of an L moving along its long leg: the aperture case of the tracker tests."""
from __future__ import annotations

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
