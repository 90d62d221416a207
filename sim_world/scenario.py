"""
Scenario files: obstacles, start, goal and episode limits, loaded from and saved to YAML.

A scenario file (``config/scenarios/map-N.yaml``) looks like::

    name: map-2
    start: [0.0, -5.0]          # [m]
    goal: [0.0, 5.0]            # [m]
    time_limit_s: 10.0
    goal_tolerance_m: 0.3
    vehicle_radius_m: 0.2
    expected_ellipses: 2        # ground-truth ellipse count (DESIGN §7)
    optimal_clusters: 2         # cluster count given to baselines that need one
    obstacles:
      - {id: 1, kind: plus, params: {length: 2.0, width: 0.4}, pose: [-5.0, -2.0, 0.0],
         velocity: [5.0, 2.0], omega: pi/2, n_points: 214, sampling: area}

Angles and rates may be written as simple expressions of ``pi`` (``pi/2``, ``-pi/4``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
import math
from pathlib import Path
import re
from typing import Any, Mapping

from sim_world.obstacles import ELLIPSES_PER_KIND, SAMPLING_MODES, shape_polygon
import yaml

PAPER_MAPS = ('map-1', 'map-2', 'map-3', 'map-4', 'map-5')
SCENARIO_SUBDIR = Path('config') / 'scenarios'
SHARE_SUBDIR = Path('share') / 'ellipsoid_nav' / 'config' / 'scenarios'
_EXPRESSION = re.compile(r'^[\s0-9.eE+\-*/()pi]+$')


def parse_number(value: Any, name: str = 'value') -> float:
    """Return ``value`` as a float; strings may be arithmetic in ``pi`` (``'pi/2'``)."""
    if isinstance(value, bool):
        raise ValueError(f'{name}: expected a number, got {value!r}')
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, str) and _EXPRESSION.match(value):
        try:
            return float(eval(value, {'__builtins__': {}}, {'pi': math.pi}))  # noqa: S307
        except (SyntaxError, ZeroDivisionError, NameError, TypeError):
            pass
    raise ValueError(f'{name}: expected a number or a pi expression, got {value!r}')


@dataclass
class ObstacleSpec:
    """One rigid obstacle: shape, pose at t = 0 and constant linear and angular velocity."""

    id: int  # noqa: A003 (the scenario files' field name)
    kind: str                                  # see sim_world.obstacles
    params: dict[str, Any]                     # shape parameters [m]
    x: float = 0.0                             # reference point at t = 0 [m]
    y: float = 0.0                             # [m]
    theta: float = 0.0                         # [rad]
    vx: float = 0.0                            # [m/s]
    vy: float = 0.0                            # [m/s]
    omega: float = 0.0                         # [rad/s], CCW about the reference point
    n_points: int = 100                        # points sampled on the shape
    sampling: str = 'area'                     # 'area' or 'edges'

    @property
    def expected_ellipses(self) -> int:
        """Ellipses a good identification finds for this shape (1 convex, 2 plus or L)."""
        return ELLIPSES_PER_KIND[self.kind]

    @property
    def is_static(self) -> bool:
        """Tell whether the obstacle neither moves nor turns."""
        return self.vx == 0.0 and self.vy == 0.0 and self.omega == 0.0

    def validate(self) -> None:
        """Raise ``ValueError`` on an unknown kind, bad params, sampling or point count."""
        shape_polygon(self.kind, self.params)
        if self.sampling not in SAMPLING_MODES:
            raise ValueError(f'obstacle {self.id}: sampling must be one of {SAMPLING_MODES}')
        if self.n_points < 1:
            raise ValueError(f'obstacle {self.id}: n_points must be >= 1')

    def to_dict(self) -> dict[str, Any]:
        """Return the YAML form (pose and velocity as lists)."""
        return {'id': self.id, 'kind': self.kind, 'params': dict(self.params),
                'pose': [self.x, self.y, self.theta], 'velocity': [self.vx, self.vy],
                'omega': self.omega, 'n_points': self.n_points, 'sampling': self.sampling}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> 'ObstacleSpec':
        """Build from the YAML form; ``pose`` defaults to the origin, ``velocity`` to zero."""
        known = {'id', 'kind', 'params', 'pose', 'velocity', 'omega', 'n_points', 'sampling'}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f'unknown obstacle key(s): {sorted(unknown)}')
        oid = int(data['id'])
        pose = [parse_number(v, f'obstacle {oid} pose') for v in data.get('pose', [0, 0, 0])]
        vel = [parse_number(v, f'obstacle {oid} velocity') for v in data.get('velocity', [0, 0])]
        if len(pose) != 3 or len(vel) != 2:
            raise ValueError(f'obstacle {oid}: pose needs [x, y, theta], velocity [vx, vy]')
        params = {k: (v if isinstance(v, list) else parse_number(v, f'obstacle {oid} {k}'))
                  for k, v in dict(data.get('params', {})).items()}
        spec = cls(id=oid, kind=str(data['kind']), params=params, x=pose[0], y=pose[1],
                   theta=pose[2], vx=vel[0], vy=vel[1],
                   omega=parse_number(data.get('omega', 0.0), f'obstacle {oid} omega'),
                   n_points=int(data.get('n_points', 100)),
                   sampling=str(data.get('sampling', 'area')))
        spec.validate()
        return spec


@dataclass
class Scenario:
    """A world to drive through: obstacles, the vehicle's start and goal, episode limits."""

    name: str
    obstacles: list[ObstacleSpec]
    start: tuple[float, float]                 # vehicle start, at rest [m]
    goal: tuple[float, float]                  # [m]
    time_limit_s: float = 10.0                 # episode ends as 'timeout' after this [s]
    goal_tolerance_m: float = 0.3              # 'reached' within this distance [m]
    vehicle_radius_m: float = 0.2              # disc used for collisions [m]
    expected_ellipses: int = 0                 # ground-truth ellipse count (DESIGN §7)
    optimal_clusters: int = 0                  # cluster count for baselines needing one
    description: str = ''
    bounds: list[float] = field(default_factory=list)   # [xmin, ymin, xmax, ymax] for pictures

    @property
    def n_points(self) -> int:
        """Total obstacle points per map-mode frame."""
        return sum(spec.n_points for spec in self.obstacles)

    @property
    def distance_m(self) -> float:
        """Straight-line start-to-goal distance [m]."""
        return math.dist(self.start, self.goal)

    def validate(self) -> None:
        """Raise ``ValueError`` on duplicate ids, bad obstacles or non-positive limits."""
        ids = [spec.id for spec in self.obstacles]
        if len(ids) != len(set(ids)):
            raise ValueError(f'{self.name}: duplicate obstacle ids {ids}')
        for spec in self.obstacles:
            spec.validate()
        if self.time_limit_s <= 0 or self.goal_tolerance_m <= 0 or self.vehicle_radius_m <= 0:
            raise ValueError(f'{self.name}: time limit, goal tolerance and radius must be > 0')
        if self.bounds and len(self.bounds) != 4:
            raise ValueError(f'{self.name}: bounds must be [xmin, ymin, xmax, ymax]')

    def to_dict(self) -> dict[str, Any]:
        """Return the YAML form."""
        data = asdict(self)
        data['start'] = [float(v) for v in self.start]
        data['goal'] = [float(v) for v in self.goal]
        data['obstacles'] = [spec.to_dict() for spec in self.obstacles]
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> 'Scenario':
        """
        Build and validate from the YAML form.

        ``expected_ellipses`` defaults to the sum of the shapes' counts and
        ``optimal_clusters`` to ``expected_ellipses``.
        """
        obstacles = [ObstacleSpec.from_dict(item) for item in data.get('obstacles', []) or []]
        expected = int(data.get('expected_ellipses', 0)) or sum(
            spec.expected_ellipses for spec in obstacles)
        scenario = cls(
            name=str(data['name']), obstacles=obstacles,
            start=_pair(data['start'], 'start'), goal=_pair(data['goal'], 'goal'),
            time_limit_s=parse_number(data.get('time_limit_s', 10.0), 'time_limit_s'),
            goal_tolerance_m=parse_number(data.get('goal_tolerance_m', 0.3), 'goal_tolerance_m'),
            vehicle_radius_m=parse_number(data.get('vehicle_radius_m', 0.2), 'vehicle_radius_m'),
            expected_ellipses=expected,
            optimal_clusters=int(data.get('optimal_clusters', 0)) or expected,
            description=str(data.get('description', '')),
            bounds=[parse_number(v, 'bounds') for v in data.get('bounds', []) or []])
        scenario.validate()
        return scenario


def _pair(value: Any, name: str) -> tuple[float, float]:
    values = [parse_number(v, name) for v in value]
    if len(values) != 2:
        raise ValueError(f'{name}: expected [x, y], got {value!r}')
    return (values[0], values[1])


def save_scenario(scenario: Scenario, path: str | Path) -> Path:
    """Write ``scenario`` as YAML to ``path`` and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, 'w', encoding='utf-8') as stream:
        yaml.safe_dump(scenario.to_dict(), stream, sort_keys=False, default_flow_style=None)
    return path


def scenario_dirs() -> list[Path]:
    """
    Return the directories searched for named scenarios.

    Source tree first, then every ``share/ellipsoid_nav/config/scenarios`` above this module
    or in ``AMENT_PREFIX_PATH``.
    """
    import os

    here = Path(__file__).resolve()
    candidates = [here.parents[1] / SCENARIO_SUBDIR]
    candidates += [parent / SHARE_SUBDIR for parent in here.parents]
    candidates += [Path(prefix) / SHARE_SUBDIR
                   for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
                   if prefix]
    seen: list[Path] = []
    for path in candidates:
        if path.is_dir() and path not in seen:
            seen.append(path)
    return seen


def resolve_scenario_path(name_or_path: str | Path) -> Path:
    """Return the file for a scenario name (``map-3``) or path; ``FileNotFoundError`` if none."""
    path = Path(name_or_path)
    if path.suffix in ('.yaml', '.yml') or path.is_file():
        if path.is_file():
            return path
        raise FileNotFoundError(f'scenario file not found: {path}')
    for directory in scenario_dirs():
        candidate = directory / f'{name_or_path}.yaml'
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f'no scenario named {name_or_path!r} in '
                            f'{[str(d) for d in scenario_dirs()]}')


def load_scenario(name_or_path: str | Path) -> Scenario:
    """
    Load a scenario by name or by path to a YAML file.

    A name is ``map-1`` … ``map-5`` or any file in the scenario dirs.
    """
    with open(resolve_scenario_path(name_or_path), encoding='utf-8') as stream:
        data = yaml.safe_load(stream)
    if not isinstance(data, Mapping):
        raise ValueError(f'{name_or_path}: a scenario file holds a mapping')
    return Scenario.from_dict(data)
