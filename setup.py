"""ament_python package ellipsoid_nav: `colcon build` on a Jazzy install, or `pip install .`."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE_NAME = 'ellipsoid_nav'

setup(
    name=PACKAGE_NAME,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE_NAME]),
        ('share/' + PACKAGE_NAME, ['package.xml']),
        ('share/' + PACKAGE_NAME + '/config', glob('config/*.yaml')),
        ('share/' + PACKAGE_NAME + '/config/scenarios', glob('config/scenarios/*.yaml')),
        ('share/' + PACKAGE_NAME + '/launch', glob('launch/*.launch.py')),
        ('share/' + PACKAGE_NAME + '/rviz', glob('rviz/*.rviz')),
        ('share/' + PACKAGE_NAME + '/foxglove', glob('foxglove/*.json')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='ellipsoid_nav maintainers',
    maintainer_email='ellipsoid-nav@example.com',
    description=('Ellipse obstacle identification, tracking and MPC navigation '
                 '(Kaymaz & Ure 2023).'),
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'sim_world_node = ellipsoid_nav.sim_world_node:main',
            'perception_node = ellipsoid_nav.perception_node:main',
            'planner_node = ellipsoid_nav.planner_node:main',
            'bag_recorder = ellipsoid_nav.recorder_node:main',
            'ellipsoid-nav = ellipsoid_tools.cli:main',
        ],
    },
)
