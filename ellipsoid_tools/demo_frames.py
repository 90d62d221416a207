"""
The demo's sensing and frames: which sensing the base gets, where the laser sits, what is kept.

``ellipsoid-nav demo --laser-offset X`` puts the sim's sensor in its own frame ``laser``, X m
ahead of ``base_link``, with the cloud published in that frame (``cloud_frame: sensor``, as a
robot's lidar gives it), and tells perception where that frame is (``sensor_frames: [laser]``,
``sensor_poses: [X, 0, 0]``). Without tf2 nobody can record ``/tf_static``, so the demo writes
the perception parameters it used into the bag directory (:data:`RECORDED_PERCEPTION_PARAMS`,
a ROS params file: config/perception.yaml with the demo's overrides) and ``ellipsoid-nav
replay`` places the frames from it (``replay_inputs.recorded_sensor_poses``).

Defaults by base (:func:`resolve_sensing`): the holonomic point mass keeps the paper's setting
(every map point, in the fixed frame, no laser); the unicycle, the robot-like base, gets lidar
sensing and the 0.1 m laser (issue 14). Explicit flags win.

The perception parameters follow the sensing (:func:`perception_params_name`): map sensing runs
config/perception.yaml (tuned on the paper's filled maps), lidar sensing the laser file
config/perception_lidar.yaml, which reads the sim's ``/scan`` (``use_scan: true, use_points:
false``). :func:`perception_input` says which topic that is, so the demo counts and times the
messages perception answers, not a topic it ignores.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, NamedTuple

from ellipsoid_perception.config import PerceptionNodeConfig
from ellipsoid_tools.process_graph import LIDAR_PERCEPTION_PARAMS_FILE, NODE_PARAMS_FILES
import yaml

LASER_FRAME = 'laser'
ROBOT_FRAME = 'base_link'            # the sim's vehicle_frame and perception's base_frame
UNICYCLE_LASER_OFFSET_M = 0.1        # [m] the laser ahead of base_link on the unicycle
RECORDED_PERCEPTION_PARAMS = 'perception_params.yaml'   # in the bag directory
PERCEPTION_NODE = 'perception_node'


def resolve_sensing(base_type: str, sensing: str | None,
                    laser_offset_m: float | None) -> tuple[bool, float]:
    """
    Return ``(lidar, laser_offset_m)``: the flags given, else the base's defaults.

    :param sensing: ``'map'``, ``'lidar'`` or None (the unicycle: lidar; holonomic: map).
    :param laser_offset_m: laser ahead of base_link [m], 0 = no laser frame (the sensor at the
        vehicle origin), None = 0.1 m on the unicycle, 0 on the holonomic base.
    """
    unicycle = base_type == 'unicycle'
    lidar = unicycle if sensing is None else sensing == 'lidar'
    if laser_offset_m is None:
        laser_offset_m = UNICYCLE_LASER_OFFSET_M if unicycle else 0.0
    return lidar, float(laser_offset_m)


class PerceptionInput(NamedTuple):
    """The input perception answers: its topic and what to call its messages in reports."""

    topic: str      # '/obstacles/points' or '/scan' (the node config's topic names)
    kind: str       # 'clouds' or 'scans'


def perception_params_name(lidar: bool) -> str:
    """Return the perception parameter file in config/ for the sensing: the laser one in lidar."""
    return LIDAR_PERCEPTION_PARAMS_FILE if lidar else NODE_PARAMS_FILES[PERCEPTION_NODE]


def perception_input(params_file: Path) -> PerceptionInput:
    """
    Return the input the perception node started with ``params_file`` answers.

    A file that enables only the scan answers scans; otherwise the clouds (with both inputs
    enabled the sim's scan and cloud carry the same stamps, so the cloud count stands for both).
    """
    node = PerceptionNodeConfig.from_yaml(params_file)
    if node.use_scan and not node.use_points:
        return PerceptionInput(node.scan_topic, 'scans')
    return PerceptionInput(node.points_topic, 'clouds')


def sim_frame_parameters(laser_offset_m: float) -> dict[str, Any]:
    """Return the sim's overrides for a laser ``laser_offset_m`` ahead ({} when 0)."""
    if laser_offset_m == 0.0:
        return {}
    return {'sensor_frame': LASER_FRAME, 'sensor_offset_x_m': float(laser_offset_m),
            'cloud_frame': 'sensor'}


def perception_frame_parameters(laser_offset_m: float) -> dict[str, Any]:
    """Return perception's overrides that place the laser frame on the robot ({} when 0)."""
    if laser_offset_m == 0.0:
        return {}
    return {'sensor_frames': [LASER_FRAME], 'sensor_poses': [float(laser_offset_m), 0.0, 0.0]}


def write_perception_params(bag_dir: Path, config_file: Path,
                            overrides: Mapping[str, Any]) -> Path:
    """
    Write the perception parameters a run used into its bag directory; return the file.

    The file is ``config_file`` (a ROS params file) with ``overrides`` set in its
    ``perception_node`` section: loadable as ``--params-file`` or
    ``PerceptionNodeConfig.from_yaml``, and what replay reads the sensor poses from.
    """
    document = yaml.safe_load(Path(config_file).read_text(encoding='utf-8')) or {}
    section = document.setdefault(PERCEPTION_NODE, {}).setdefault('ros__parameters', {})
    section.update(dict(overrides))
    path = Path(bag_dir) / RECORDED_PERCEPTION_PARAMS
    header = (f'# The perception_node parameters of the run recorded here ({config_file.name} '
              'with the overrides of ellipsoid-nav demo);\n# ellipsoid-nav replay takes the '
              'sensor poses from it when the bag has no /tf_static.\n')
    path.write_text(header + yaml.safe_dump(document, sort_keys=False), encoding='utf-8')
    return path


def recorded_params_file(bag: str | Path) -> Path | None:
    """Return the recorded perception params file of a bag directory, None when there is none."""
    path = Path(bag) / RECORDED_PERCEPTION_PARAMS
    return path if Path(bag).is_dir() and path.is_file() else None
