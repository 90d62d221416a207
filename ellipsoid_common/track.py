"""
The value types that cross module boundaries: one tracked ellipse with its motion estimate.

``Track`` is what perception outputs, what the ``/ellipses`` array carries row by row, and what
the planner predicts forward. It is a plain frozen dataclass so the planner and the tools depend
on nothing but this file.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Track:
    """
    A tracked ellipse at one source stamp.

    Standard form: ``(x - c)^T R(theta)^T H R(theta) (x - c) <= 1`` with semi-axes ``r1 <= r2``
    and ``theta`` in [0, pi) the angle of the ``r2`` axis.
    """

    id: int  # noqa: A003 - persistent track id; the /ellipses field name, part of the contract
    stamp: float             # source cloud stamp [s]
    cx: float                # centre x [m, fixed frame]
    cy: float                # centre y [m, fixed frame]
    r1: float                # minor semi-axis [m]
    r2: float                # major semi-axis [m]
    theta: float             # angle of the r2 axis [rad], in [0, pi)
    vx: float = 0.0          # linear velocity x [m/s]
    vy: float = 0.0          # linear velocity y [m/s]
    omega: float = 0.0       # angular velocity [rad/s], CCW positive
    # Variances of (vx, vy, omega) from the Kalman filter [m²/s², m²/s², rad²/s²].
    var_vx: float = 0.0
    var_vy: float = 0.0
    var_omega: float = 0.0
    age: int = 1             # frames this track has been matched (1 = new)
    # 1: static by the beams' evidence (occupancy grid, EvidenceConfig): velocity held at 0.
    static: int = 0

    @property
    def center(self) -> np.ndarray:
        """Centre ``[cx, cy]`` [m]."""
        return np.array([self.cx, self.cy])

    @property
    def velocity(self) -> np.ndarray:
        """Linear velocity ``[vx, vy]`` [m/s]."""
        return np.array([self.vx, self.vy])


# Columns of the /ellipses array in the order we write them (DESIGN §3: consumers look them up
# by name, so more may be appended without breaking anyone).
TRACK_FIELDS: tuple[str, ...] = ('id', 'stamp', 'cx', 'cy', 'r1', 'r2', 'theta', 'vx', 'vy',
                                 'omega', 'var_vx', 'var_vy', 'var_omega', 'age', 'static')
REQUIRED_TRACK_FIELDS: tuple[str, ...] = TRACK_FIELDS[:10]


def track_to_row(track: Track) -> list[float]:
    """Return the track's values in ``TRACK_FIELDS`` order."""
    return [float(getattr(track, name)) for name in TRACK_FIELDS]


def track_from_columns(columns: dict[str, float]) -> Track:
    """Build a track from named values; optional columns default as in the dataclass."""
    kwargs = {name: columns[name] for name in TRACK_FIELDS if name in columns}
    kwargs['id'] = int(kwargs['id'])
    for name in ('age', 'static'):
        if name in kwargs:
            kwargs[name] = int(kwargs[name])
    return Track(**kwargs)
