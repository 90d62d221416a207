"""
The options of the MPC's solvers, from the planner config (``solver``: IPOPT or fatrop).

A cold and a warm solver share the NLP: an interior-point warm start helps only when the duals
are good, so a cold start (first solve, after a failure, a detour guess) uses default settings.
"""
from __future__ import annotations

from ellipsoid_planner.config import PlannerConfig

FATROP_WARM_MU = 1e-3   # initial barrier parameter of a warm fatrop solve (cold: 0.1)


def ipopt_options(cfg: PlannerConfig, warm: bool) -> dict:
    """Return the ``nlpsol('ipopt')`` options: silent, capped; ``warm`` takes start duals."""
    options = {
        'print_time': False,
        'ipopt.print_level': 0,
        'ipopt.sb': 'yes',
        'ipopt.max_iter': cfg.max_iter,
        'ipopt.max_cpu_time': cfg.max_cpu_time,
        'ipopt.tol': cfg.tol,
        'ipopt.acceptable_tol': cfg.acceptable_tol,
        'ipopt.acceptable_iter': 5,
        'ipopt.hessian_approximation': cfg.hessian_approximation,
        'ipopt.mu_strategy': 'adaptive',
        # MUMPS' own matrix scalings cost more than they help on this small, IPOPT-scaled
        # KKT system: a 3-iteration warm solve of the Map-5 loop 4.6 -> 3.8 ms (same
        # iterations and cost), loop p95 20-23 -> 17-18 ms (`ellipsoid-nav bench speed`).
        'ipopt.mumps_permuting_scaling': 0,
        'ipopt.mumps_scaling': 0,
    }
    if warm:
        options.update({
            'ipopt.warm_start_init_point': 'yes',
            'ipopt.warm_start_bound_push': 1e-6,
            'ipopt.warm_start_slack_bound_push': 1e-6,
            'ipopt.warm_start_mult_bound_push': 1e-6,
        })
    return options


def fatrop_options(cfg: PlannerConfig, warm: bool) -> dict:
    """
    Return fatrop's own options (the ``fatrop`` dict): IPOPT's iteration cap and tolerance.

    The casadi 3.8 interface rejects ``acceptable_tol`` and the ``warm_start_*`` options; a
    warm start lowers the initial barrier instead (the start is near the solution).
    """
    options = {'max_iter': cfg.max_iter, 'tol': cfg.tol}
    if warm:
        options.update({'mu_init': FATROP_WARM_MU, 'bound_push': 1e-6})
    return options
