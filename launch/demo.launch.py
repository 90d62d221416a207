"""
The ellipsoid_nav graph on a real Jazzy install: ``ros2 launch ellipsoid_nav demo.launch.py``.

By default the closed-loop demo: the same four processes as ``ellipsoid-nav demo`` (sim world,
perception, planner, bag recorder) with the installed parameter files. Arguments:

* demo: ``scenario:=map-3``, ``sensing_mode:=lidar``, ``lockstep:=true``, ``record:=true``,
  ``bag_path:=...``, ``use_sim_time:=true`` (every node on the sim's ``/clock``). Perception
  gets ``config/perception.yaml`` (tuned on the paper's maps) in map sensing and the laser
  file ``config/perception_lidar.yaml`` (which reads ``/scan``) in lidar sensing or with
  ``use_scan:=true``, as ``ellipsoid-nav demo`` does.
* a real robot: ``sim:=false`` (no sim node; set ``use_sim_time:=false`` too unless a bag or
  a simulator publishes ``/clock``), ``use_scan:=true`` (LaserScan input instead of
  PointCloud2, and the laser parameter file; ``false``: the cloud, whatever the file says; not
  given: as the file says), topic remaps ``cloud_topic:=``, ``scan_topic:=``, ``odom_topic:=``,
  ``cmd_vel_topic:=``, ``cmd_force_topic:=``, ``base_type:=unicycle`` (differential drive:
  ``/cmd_vel`` carries (v, omega); ``holonomic`` = the paper's point mass),
  ``publish_cmd_vel:=true`` (holonomic base driven by ``/cmd_vel``), and the laser's static
  pose when tf2 is not used: ``sensor_frames:="['laser']" sensor_poses:="[0.1, 0.0, 0.0]"``.
* views: ``rviz:=true`` starts rviz2 with the installed ``rviz/ellipsoid_nav.rviz``; the
  Foxglove layout is ``share/ellipsoid_nav/foxglove/ellipsoid_nav.json``.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
import yaml

PACKAGE = 'ellipsoid_nav'
# (topic the nodes use, launch argument that renames it): applied to every node as remappings.
REMAPPED_TOPICS = (('/obstacles/points', 'cloud_topic'), ('/scan', 'scan_topic'),
                   ('/odom', 'odom_topic'), ('/cmd_vel', 'cmd_vel_topic'),
                   ('/cmd_force', 'cmd_force_topic'))
# Perception's parameter file by input (ellipsoid_tools.demo_frames.perception_params_name):
# the laser tuning for a laser, the paper's map tuning otherwise.
PERCEPTION_PARAMS_FILES = {'map': 'perception.yaml', 'lidar': 'perception_lidar.yaml'}


def _share(*parts: str) -> str:
    return os.path.join(get_package_share_directory(PACKAGE), *parts)


def _params_file(name: str) -> str:
    return _share('config', name)


def _as_bool(name: str) -> ParameterValue:
    return ParameterValue(LaunchConfiguration(name), value_type=bool)


def _arguments() -> list[DeclareLaunchArgument]:
    """Declare every launch argument with its default and what it does."""
    specs = [
        ('scenario', 'map-5', 'Scenario name (map-1 ... map-5) or a YAML path (sim only)'),
        ('use_sim_time', 'true', 'Run every node on /clock (the sim publishes it)'),
        ('lockstep', 'true', 'The sim steps only once perception and planner answered the '
                             'frame (synchronous loop, same outcome on any machine); false = '
                             'free run on its timer'),
        ('record', 'true', 'Record the demo topics to a rosbag2 MCAP bag'),
        ('bag_path', 'ellipsoid_nav_demo_bag', 'Output bag directory'),
        ('sensing_mode', 'map', "Sim sensing: 'map' (every obstacle point, perception.yaml) "
                                "or 'lidar' (also publishes /scan; perception runs "
                                'perception_lidar.yaml, which reads it)'),
        ('sim', 'true', 'Start the sim world node; false = a real robot (or a bag) provides '
                        'the sensor and odometry topics and takes the commands'),
        ('rviz', 'false', 'Start rviz2 with the installed rviz/ellipsoid_nav.rviz'),
        ('use_scan', '', "'true': perception subscribes to the LaserScan topic instead of "
                         "the PointCloud2 one (with perception_lidar.yaml); 'false': the "
                         "PointCloud2; '' = as the parameter file says (perception.yaml: "
                         'the cloud, perception_lidar.yaml: the scan)'),
        ('base_type', 'holonomic', "'holonomic' (point mass, /cmd_force) or 'unicycle' "
                                   '(differential drive, (v, omega) on cmd_vel)'),
        ('publish_cmd_vel', 'false', 'Holonomic base: also publish vx, vy on cmd_vel'),
        ('sensor_frames', '[]', "Sensor frames known without tf2, YAML list, e.g. ['laser']"),
        ('sensor_poses', '[]', 'Their static poses in base_link, flat x, y, yaw per frame, '
                               'e.g. [0.1, 0.0, 0.0]'),
    ]
    specs += [(argument, topic, f'Topic the nodes use for {topic} (remapping)')
              for topic, argument in REMAPPED_TOPICS]
    return [DeclareLaunchArgument(name, default_value=default, description=text)
            for name, default, text in specs]


def _sensor_params(context) -> list[dict]:
    """Return the sensor-pose parameters when given (ROS parameters cannot be empty lists)."""
    frames = yaml.safe_load(LaunchConfiguration('sensor_frames').perform(context)) or []
    poses = yaml.safe_load(LaunchConfiguration('sensor_poses').perform(context)) or []
    if not frames:
        return []
    return [{'sensor_frames': [str(f) for f in frames],
             'sensor_poses': [float(p) for p in poses]}]


def _uses_laser(context) -> bool:
    """Tell whether perception reads a laser: the sim's lidar, or use_scan:=true."""
    use_scan = LaunchConfiguration('use_scan').perform(context).strip().lower()
    sensing = LaunchConfiguration('sensing_mode').perform(context).strip().lower()
    return use_scan == 'true' or (sensing == 'lidar' and use_scan != 'false')


def _perception_params_file(context) -> str:
    """Return perception's parameter file name: the laser one when it reads a laser."""
    return PERCEPTION_PARAMS_FILES['lidar' if _uses_laser(context) else 'map']


def _input_params(context) -> list[dict]:
    """Return the input switches when use_scan is given (else the file's own choice)."""
    use_scan = LaunchConfiguration('use_scan').perform(context).strip().lower()
    if use_scan not in ('true', 'false'):
        return []
    return [{'use_scan': use_scan == 'true', 'use_points': use_scan != 'true'}]


def _lockstep(context) -> bool:
    """Tell whether the sim runs in lockstep (``lockstep:=true``)."""
    return LaunchConfiguration('lockstep').perform(context).strip().lower() == 'true'


def _sim_timing(context) -> list[dict]:
    """Return the free-running sim's ``command_timing: arrival`` (as a real base; §5)."""
    return [] if _lockstep(context) else [{'command_timing': 'arrival'}]


def _planner_timing(context) -> list[dict]:
    """
    Return ``latency_compensation: none`` for lockstep (docs/design.md §5).

    A lockstep sim waits for every command, so nothing is late and the planner must not
    predict past its odometry; a free run keeps the parameter file's ``auto``.
    """
    return [{'latency_compensation': 'none'}] if _lockstep(context) else []


def _nodes(context) -> list[Node]:
    """Return the graph's nodes (evaluated at launch time for the optional sensor poses)."""
    use_sim_time = LaunchConfiguration('use_sim_time')
    sim_time = {'use_sim_time': ParameterValue(use_sim_time, value_type=bool)}
    remappings = [(topic, LaunchConfiguration(argument)) for topic, argument in REMAPPED_TOPICS]
    base = {'base_type': LaunchConfiguration('base_type')}
    return [
        Node(package=PACKAGE, executable='sim_world_node', name='sim_world_node',
             output='screen', condition=IfCondition(LaunchConfiguration('sim')),
             remappings=remappings,
             parameters=[_params_file('sim_world.yaml'),
                         {'scenario': LaunchConfiguration('scenario'),
                          'publish_clock': ParameterValue(use_sim_time, value_type=bool),
                          'lockstep': _as_bool('lockstep'),
                          'sensing_mode': LaunchConfiguration('sensing_mode')},
                         *_sim_timing(context), base, sim_time]),
        Node(package=PACKAGE, executable='perception_node', name='perception_node',
             output='screen', remappings=remappings,
             parameters=[_params_file(_perception_params_file(context)),
                         *_input_params(context), sim_time, *_sensor_params(context)]),
        Node(package=PACKAGE, executable='planner_node', name='planner_node',
             output='screen', remappings=remappings,
             parameters=[_params_file('planner.yaml'),
                         {'publish_cmd_vel': _as_bool('publish_cmd_vel')},
                         *_planner_timing(context), base, sim_time]),
        Node(package=PACKAGE, executable='bag_recorder', name='bag_recorder',
             output='screen', condition=IfCondition(LaunchConfiguration('record')),
             # Wall clock on purpose: its discovery timer must tick while the sim holds
             # /clock at 0 waiting for its peers (log times are wall time, like rosbag2).
             parameters=[_params_file('bag_recorder.yaml'),
                         {'bag_path': LaunchConfiguration('bag_path')}]),
        Node(package='rviz2', executable='rviz2', name='rviz2', output='screen',
             condition=IfCondition(LaunchConfiguration('rviz')),
             arguments=['-d', _share('rviz', 'ellipsoid_nav.rviz')], parameters=[sim_time]),
    ]


def generate_launch_description() -> LaunchDescription:
    """Declare the arguments and the nodes."""
    return LaunchDescription([*_arguments(), OpaqueFunction(function=_nodes)])
