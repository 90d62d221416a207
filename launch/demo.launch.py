"""
Closed-loop demo for a real Jazzy install: ``ros2 launch ellipsoid_nav demo.launch.py``.

Starts the same four processes as ``ellipsoid-nav demo`` (sim world, perception, planner, bag
recorder) with the installed parameter files. Arguments: ``scenario:=map-3``,
``use_sim_time:=true``, ``lockstep:=false``, ``record:=false``,
``bag_path:=/tmp/ellipsoid_nav_demo``.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = 'ellipsoid_nav'


def _params_file(name: str) -> str:
    return os.path.join(get_package_share_directory(PACKAGE), 'config', name)


def generate_launch_description() -> LaunchDescription:
    """Declare the demo's arguments and its four nodes."""
    scenario = LaunchConfiguration('scenario')
    use_sim_time = LaunchConfiguration('use_sim_time')
    sim_time = {'use_sim_time': ParameterValue(use_sim_time, value_type=bool)}
    return LaunchDescription([
        DeclareLaunchArgument('scenario', default_value='map-5',
                              description='Scenario name (map-1 ... map-5) or a YAML path'),
        DeclareLaunchArgument('use_sim_time', default_value='true',
                              description='Run every node on the /clock the sim publishes'),
        DeclareLaunchArgument('lockstep', default_value='true',
                              description='The sim steps only once perception and planner '
                                          'answered the frame (synchronous loop, same outcome '
                                          'on any machine); false = free run on its timer'),
        DeclareLaunchArgument('record', default_value='true',
                              description='Record the demo topics to a rosbag2 MCAP bag'),
        DeclareLaunchArgument('bag_path', default_value='ellipsoid_nav_demo_bag',
                              description='Output bag directory'),
        Node(package=PACKAGE, executable='sim_world_node', name='sim_world_node',
             output='screen',
             parameters=[_params_file('sim_world.yaml'),
                         {'scenario': scenario,
                          'publish_clock': ParameterValue(use_sim_time, value_type=bool),
                          'lockstep': ParameterValue(LaunchConfiguration('lockstep'),
                                                     value_type=bool)},
                         sim_time]),
        Node(package=PACKAGE, executable='perception_node', name='perception_node',
             output='screen', parameters=[_params_file('perception.yaml'), sim_time]),
        Node(package=PACKAGE, executable='planner_node', name='planner_node',
             output='screen', parameters=[_params_file('planner.yaml'), sim_time]),
        Node(package=PACKAGE, executable='bag_recorder', name='bag_recorder',
             output='screen', condition=IfCondition(LaunchConfiguration('record')),
             # Wall clock on purpose: its discovery timer must tick while the sim holds
             # /clock at 0 waiting for its peers (log times are wall time, like rosbag2).
             parameters=[_params_file('bag_recorder.yaml'),
                         {'bag_path': LaunchConfiguration('bag_path')}]),
    ])
