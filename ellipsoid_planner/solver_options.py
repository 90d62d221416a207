"""
The MPC's solvers and their options, from the planner config (``solver``: IPOPT, fatrop, SCP).

A cold and a warm solver share the NLP: an interior-point warm start helps only when the duals
are good, so a cold start (first solve, after a failure, a detour guess) uses default settings.
"""
from __future__ import annotations

import casadi as ca
from ellipsoid_planner.config import PlannerConfig
from ellipsoid_planner.point_mass import N_INPUT, N_STATE
from ellipsoid_planner.solver_fatrop import FatropSolver, FEASIBILITY_TOL, stage_order
from ellipsoid_planner.solver_scp import ScpSolver
import numpy as np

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
    if cfg.max_wall_time > 0.0:
        options['ipopt.max_wall_time'] = cfg.max_wall_time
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


def scp_options(cfg: PlannerConfig) -> dict:
    """Return the :class:`ScpSolver` options of the config's ``scp_*`` fields."""
    return {'qpsol': cfg.scp_qpsol, 'max_iter': cfg.scp_max_iter, 'step_tol': cfg.scp_step_tol,
            'proximal_weight': cfg.scp_proximal_weight, 'line_search': cfg.scp_line_search,
            'unconverged_max_slack': cfg.scp_unconverged_max_slack}


def make_solver(cfg: PlannerConfig, name: str, nlp: dict, warm: bool, n_slots: int,
                extra: dict):
    """
    Return the config's ``solver`` for ``nlp`` (``n_slots`` obstacle slots; IPOPT's interface).

    ``extra`` options override the derived ones (IPOPT's ``nlpsol`` options, fatrop's or the
    SCP's own). fatrop and the SCP take the NLP stage by stage (the collision rows on the
    predicted states) and certify their results themselves.
    """
    horizon = cfg.horizon
    order = stage_order(N_STATE, N_INPUT, n_slots, horizon)
    if cfg.solver == 'fatrop':
        rows = [True] * N_STATE + [False] * n_slots
        return FatropSolver(name, nlp, order, rows * horizon,
                            {**fatrop_options(cfg, warm), **extra}, cfg.max_cpu_time,
                            FEASIBILITY_TOL)
    if cfg.solver == 'scp':
        head = N_STATE * (horizon + 1) + N_INPUT * horizon
        return ScpSolver(name, nlp, order, np.arange(head, head + n_slots * horizon),
                         {**scp_options(cfg), **extra}, cfg.max_cpu_time, FEASIBILITY_TOL,
                         compiler=cfg.jit_compiler if cfg.jit else '')
    options = {**ipopt_options(cfg, warm), **extra}
    if cfg.jit:
        try:
            return ca.nlpsol(name, 'ipopt', nlp, {**options, **jit_options(cfg)})
        except RuntimeError:     # no compiler, a compile error: the same NLP uncompiled
            pass
    return ca.nlpsol(name, 'ipopt', nlp, options)


def jit_options(cfg: PlannerConfig) -> dict:
    """Return casadi's ``nlpsol`` jit options: ``jit_compiler`` through the shell, -O1."""
    return {'jit': True, 'compiler': 'shell',
            'jit_options': {'compiler': cfg.jit_compiler, 'flags': ['-O1'], 'verbose': False}}
