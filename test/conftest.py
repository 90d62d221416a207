"""Test-wide settings: DDS stays on loopback and each run gets its own ROS domain (DESIGN §2)."""
import os
import random

# Set before any test imports rclpy, and inherited by every process a test starts.
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
if 'ELLIPSOID_NAV_TEST_DOMAIN_FIXED' not in os.environ:
    os.environ['ROS_DOMAIN_ID'] = str(random.Random(os.getpid()).randint(1, 200))
os.environ.setdefault('MPLBACKEND', 'Agg')
