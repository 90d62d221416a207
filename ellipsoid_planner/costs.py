"""
The MPC's stage cost of the state error, one function for both planner profiles.

The paper's eq. (mpc) tracks the goal with ``e' Q e``; the fast profile (issue 13) replaces
the position part by a smoothed distance (see :func:`state_cost`).
"""
from __future__ import annotations

import casadi as ca


def state_cost(error: ca.SX, q: ca.DM, position_cost: str, smoothing: float) -> ca.SX:
    """
    Return one stage's cost of the state error ``x - (goal, 0, 0)`` (CasADi expression).

    ``'quadratic'``: ``e' Q e`` (the paper). ``'distance'``: the position part is
    ``sqrt(e_p' Q_p e_p + eps^2)`` with ``eps = smoothing`` [m], a smoothed distance whose pull
    does not grow with the distance, so a far goal neither outweighs the collision slacks nor
    makes the NLP stiff; summed over the horizon it is least for the plan that closes in
    fastest (a time-to-go cost). The velocity part stays quadratic.
    """
    if position_cost == 'quadratic':
        return ca.mtimes([error.T, q, error])
    position = ca.sqrt(ca.mtimes([error[0:2].T, q[0:2, 0:2], error[0:2]]) + smoothing ** 2)
    return position + ca.mtimes([error[2:4].T, q[2:4, 2:4], error[2:4]])
