"""
What ``bench paper`` runs: closed-loop episodes as tasks, and the process pool that runs them.

A :class:`PaperPlan` says which maps, methods and random seeds one run covers (the full run or
``--quick``), in map sensing and in lidar sensing. A :class:`Task` is one scenario (a map, or a
seeded random scenario), one Table II method and one sensing mode (``map``: every obstacle point,
the paper; ``lidar``: the sim's ray-cast lidar, :func:`bench_sim_config`, seen by *ours* with
``config/perception_lidar.yaml``, :func:`bench_perception_config`); a worker tunes the
baseline's parameter on the scenario (:mod:`ellipsoid_tools.paper_tuning`), runs the episode
in-process with :func:`ellipsoid_tools.closed_loop.run_episode` and returns a
:class:`TaskResult` (never raises). :func:`run_tasks` spreads tasks over ``--jobs`` processes.
"""
from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass, field
import multiprocessing
from pathlib import Path
import sys
import traceback
from typing import Any

from ellipsoid_perception.config import PerceptionConfig
from ellipsoid_planner.config import PlannerConfig
from ellipsoid_planner.limits import bang_bang_time
from ellipsoid_tools.closed_loop import run_episode
from ellipsoid_tools.paper_tuning import method_config, METHODS, tune_baseline, TuningRow
import numpy as np
from sim_world.config import LidarConfig, SimConfig
from sim_world.generator import generate_scenario, LAYOUTS
from sim_world.scenario import load_scenario
from tqdm import tqdm

try:    # optional: without it BLAS may use every core in every worker
    from threadpoolctl import threadpool_limits
except ImportError:
    threadpool_limits = None

TABLE_MAPS: tuple[str, ...] = ('map-1', 'map-3', 'map-4', 'map-5')
ALL_MAPS: tuple[str, ...] = ('map-1', 'map-2', 'map-3', 'map-4', 'map-5')
# One frame of these costs 0.3 s (500 points) to 6 s (2000 points) here, so 100 closed loops of
# each would take hours; the random suite runs them on a subset of arena scenarios.
SLOW_METHODS: tuple[str, ...] = ('affinity', 'meanshift')
RANDOM_SEED_BASE = 1000
# IPOPT's CPU cap per solve in benchmark episodes [s]. The node's 0.04 s keeps the benchmark
# faithful to what runs on the robot (a solve that is too slow brakes), at the price that a
# loaded machine can change an episode. 0.5 s makes episodes load-independent but lets the
# hopeless solves of bad baselines run 12x longer (the full run then takes hours, measured).
BENCH_MAX_CPU_TIME_S = 0.04
CONFIG_DIR = Path(__file__).resolve().parent.parent / 'config'
# The planner profiles every report compares, each one parameter file: the default (the nodes'
# planner.yaml: the fast profile of issue 13), Table I + our guide (the default before issue 13)
# and the paper's Table I MPC.
PROFILES: dict[str, str] = {'default': 'planner.yaml', 'table1': 'planner_table1.yaml',
                            'paper': 'planner_paper.yaml'}
PROFILE_LABELS: dict[str, str] = {'default': 'default (fast, issue 13)',
                                  'table1': 'Table I + guide', 'paper': 'paper (Table I)'}
DEFAULT_PROFILE = 'default'
# Lidar sensing (issue 16): the sim's ray-cast lidar on the vehicle, as the tracking benchmark
# drives it (360 beams all round, 1 cm range noise: a cheap real laser), and the perception file
# for real lasers. Only ours runs it: the baselines' tuning assumes the paper's filled point maps.
SENSING_MODES: tuple[str, ...] = ('map', 'lidar')
LIDAR_BEAMS = 360
LIDAR_RANGE_NOISE_M = 0.01
LIDAR_PERCEPTION_FILE = 'perception_lidar.yaml'
SUITE_DESCRIPTION = ('`sim_world.generator.generate_scenario(seed, n_static=3 + seed % 3, '
                     'n_moving=1 + (seed // 3) % 3, difficulty=0.5, '
                     'layout=corridor if seed % 4 == 3 else arena)`')


@dataclass
class PaperPlan:
    """What one ``bench paper`` run covers (the full run or ``--quick``)."""

    table_maps: tuple[str, ...]
    methods: list[str]
    random_seeds: list[int]
    random_methods: list[str]
    speed: bool
    slow_seeds: list[int] = field(default_factory=list)   # seeds of SLOW_METHODS
    lidar_maps: tuple[str, ...] = ()                       # maps of ours in lidar sensing
    lidar_seeds: list[int] = field(default_factory=list)   # random seeds in lidar sensing
    lidar_profiles: tuple[str, ...] = (DEFAULT_PROFILE,)   # planner profiles in lidar sensing
    lidar_deterministic: bool = False    # lidar episodes without the CPU cap (load-independent)

    def seeds_of(self, method: str) -> list[int]:
        """Return the random-suite seeds a method runs on."""
        return self.slow_seeds if method in SLOW_METHODS else self.random_seeds


def plan_for(args: argparse.Namespace) -> PaperPlan:
    """
    Return the full plan, or the quick one (2 maps × 2 methods + 3 random scenarios).

    Lidar sensing: the full run has every map and ``--lidar-random`` seeds with every planner
    profile; the quick one Map-1 and Map-3 and its 3 seeds with the default profile.
    """
    if args.quick:
        quick_seeds = [RANDOM_SEED_BASE + i for i in range(3)]
        return PaperPlan(('map-1', 'map-3'), ['vbgmm', 'dbscan'], quick_seeds,
                         ['vbgmm', 'dbscan'], False, lidar_maps=('map-1', 'map-3'),
                         lidar_seeds=quick_seeds,
                         lidar_deterministic=bool(getattr(args, 'deterministic', False)))
    methods = [key for key, _, _ in METHODS]
    if args.methods:
        methods = [m for m in methods if m in args.methods]
    seeds = [RANDOM_SEED_BASE + i for i in range(args.random)]
    arena = [seed for seed in seeds if seed % 4 != 3]
    lidar_random = getattr(args, 'lidar_random', None)
    lidar_seeds = seeds if lidar_random is None else \
        [RANDOM_SEED_BASE + i for i in range(lidar_random)]
    return PaperPlan(TABLE_MAPS, methods, seeds, methods, not args.no_speed,
                     slow_seeds=arena[:args.slow_subset], lidar_maps=ALL_MAPS,
                     lidar_seeds=lidar_seeds,
                     lidar_profiles=tuple(getattr(args, 'lidar_profiles', None) or PROFILES),
                     lidar_deterministic=bool(getattr(args, 'deterministic', False)))


@dataclass
class Task:
    """One closed-loop episode to run: a scenario (map name or random seed) and a method."""

    scenario: str               # map name, or 'random-<seed>'
    method: str
    seed: int = -1              # random scenario seed (-1: a map)
    tune: bool = True           # tune the baseline's parameter on this scenario first
    measure_velocity: bool = False
    profile: str = DEFAULT_PROFILE   # planner profile, a key of PROFILES
    sensing: str = 'map'             # a key of SENSING_MODES
    deterministic: bool = False      # plan without the CPU cap (closed_loop, deterministic=True)


@dataclass
class TaskResult:
    """A finished task: episode result (snapshots dropped) and the tuning it used."""

    task: Task
    episode: Any
    params: dict[str, Any] = field(default_factory=dict)
    tuning: list[TuningRow] = field(default_factory=list)
    error: str = ''


def suite_scenario(seed: int) -> Any:
    """
    Return the random-suite scenario of ``seed`` (see :data:`SUITE_DESCRIPTION`).

    ``generate_scenario`` with a layout (arena / corridor), 3–5 static and 1–3 moving or
    rotating obstacles that vary with the seed (difficulty 0.5, the generator's defaults
    otherwise).
    """
    layout = LAYOUTS[1] if seed % 4 == 3 else LAYOUTS[0]
    return generate_scenario(seed, n_static=3 + seed % 3, n_moving=1 + (seed // 3) % 3,
                             difficulty=0.5, layout=layout)


def scenario_for(task: Task) -> Any:
    """Load the task's map, or generate its random scenario."""
    if task.seed >= 0:
        return suite_scenario(task.seed)
    return load_scenario(task.scenario)


def bench_planner_config(profile: str = DEFAULT_PROFILE) -> PlannerConfig:
    """
    Return the planner config of every benchmark episode of ``profile``.

    The profile's parameter file (:data:`PROFILES`) except the CPU cap,
    :data:`BENCH_MAX_CPU_TIME_S`.
    """
    config = PlannerConfig.from_yaml(CONFIG_DIR / PROFILES[profile])
    return dataclasses.replace(config, max_cpu_time=BENCH_MAX_CPU_TIME_S)


def bench_sim_config(sensing: str = 'map') -> SimConfig:
    """
    Return the sim config of a benchmark episode in ``sensing`` (a key of SENSING_MODES).

    Map sensing is the sim's defaults (the paper); lidar sensing the sim's lidar with
    :data:`LIDAR_BEAMS` beams and :data:`LIDAR_RANGE_NOISE_M` range noise.
    """
    if sensing not in SENSING_MODES:
        raise ValueError(f'sensing must be one of {SENSING_MODES}, got {sensing!r}')
    if sensing == 'map':
        return SimConfig()
    lidar = LidarConfig(beams=LIDAR_BEAMS, range_noise_std_m=LIDAR_RANGE_NOISE_M)
    return SimConfig(sensing_mode='lidar', lidar=lidar)


def bench_perception_config() -> PerceptionConfig:
    """Return ours for lidar sensing: ``config/perception_lidar.yaml`` as it is."""
    return PerceptionConfig.from_yaml(CONFIG_DIR / LIDAR_PERCEPTION_FILE)


def time_ratio(episode: Any, scenario: Any) -> float:
    """Return time to goal / the bang-bang bound of the scenario's start-goal move (nan: none)."""
    if episode is None or not episode.reached:
        return float('nan')
    return episode.time_to_goal_s / bang_bang_time(scenario.start, scenario.goal)


def run_task(task: Task) -> TaskResult:
    """Tune (baselines) and run one episode; never raises (the error is returned)."""
    try:
        scenario = scenario_for(task)
        params, tuning = {}, []
        if task.sensing == 'lidar':
            if task.method != 'vbgmm':
                raise ValueError(f'lidar sensing runs ours (vbgmm) only, not {task.method!r}')
            config = bench_perception_config()
        else:
            if task.method != 'vbgmm' and task.tune:
                params, tuning = tune_baseline(task.method, scenario)
            config = method_config(task.method, scenario, params)
        episode = run_episode(scenario, config, bench_planner_config(task.profile),
                              bench_sim_config(task.sensing),
                              measure_velocity=task.measure_velocity,
                              deterministic=task.deterministic)
        episode.snapshots = []
        return TaskResult(task, episode, params, tuning)
    except Exception as error:   # noqa: BLE001 - one broken episode must not stop the suite
        return TaskResult(task, None, error=f'{type(error).__name__}: {error}\n'
                                            f'{traceback.format_exc(limit=4)}')


def limit_threads() -> None:
    """Keep this process on one BLAS thread: the jobs, not BLAS, use the cores."""
    if threadpool_limits is not None:
        threadpool_limits(1)


def run_tasks(tasks: list[Task], jobs: int, description: str) -> list[TaskResult]:
    """Run tasks over ``jobs`` processes with a tqdm progress bar; keep the input order."""
    results: list[TaskResult | None] = [None] * len(tasks)
    if jobs <= 1:
        limit_threads()
        for index, task in enumerate(tqdm(tasks, desc=description, file=sys.stderr)):
            results[index] = run_task(task)
        return [r for r in results if r is not None]
    context = multiprocessing.get_context('fork')
    with context.Pool(jobs, initializer=limit_threads, maxtasksperchild=20) as pool:
        indexed = pool.imap_unordered(_run_indexed, list(enumerate(tasks)))
        for index, result in tqdm(indexed, total=len(tasks), desc=description,
                                  file=sys.stderr):
            results[index] = result
    return [r for r in results if r is not None]


def expected_cost(task: Task) -> float:
    """Return the rough relative cost of a task (for ordering only: slowest first)."""
    points = {'map-1': 520, 'map-3': 248, 'map-4': 908, 'map-5': 2418}.get(task.scenario, 600)
    if task.sensing == 'lidar':
        points = 360      # at most one return per beam
    per_point = {'affinity': 50.0, 'meanshift': 10.0, 'spectral': 2.0}.get(task.method, 1.0)
    return per_point * points * (points if task.method == 'affinity' else 1000)


def _run_indexed(item: tuple[int, Task]) -> tuple[int, TaskResult]:
    index, task = item
    return index, run_task(task)


class _NoObstacles:
    """A perception that sees nothing: the free-space reference run."""

    last_stats: dict[str, float] = {}

    def update(self, points: np.ndarray, stamp: float) -> list:
        """Return no tracks."""
        return []


def free_space_time(scenario: Any, profile: str = DEFAULT_PROFILE) -> float:
    """Return the time [s] the MPC needs from start to goal with no obstacles (nan if never)."""
    empty = dataclasses.replace(scenario, obstacles=[], name=f'{scenario.name}-empty')
    episode = run_episode(empty, planner_config=bench_planner_config(profile),
                          perception=_NoObstacles(), measure_velocity=False)
    return episode.time_to_goal_s
