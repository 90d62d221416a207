"""Ellipse geometry in the paper's three forms (§III) and the OBB of two ellipses (eq. ratio).

Convention everywhere: semi-axes ``r1 <= r2``, ``theta`` in [0, pi) is the angle of the r2 axis.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Ellipse:
    """An ellipse in standard form: ``(x - c)^T R(theta)^T H(r1, r2) R(theta) (x - c) <= 1``."""

    cx: float      # centre x [m]
    cy: float      # centre y [m]
    r1: float      # minor semi-axis [m]
    r2: float      # major semi-axis [m]
    theta: float   # angle of the r2 axis [rad], in [0, pi)

    @property
    def center(self) -> np.ndarray:
        """Centre ``[cx, cy]`` [m]."""
        return np.array([self.cx, self.cy])

    @property
    def area(self) -> float:
        """Area ``pi r1 r2`` [m^2] (the paper's 'volume' in 2D)."""
        return float(np.pi * self.r1 * self.r2)
