"""latte_ros: LiDAR pre-labelling (sensor fusion, one-click boxes, tracking) for ROS 2.

Modules directly under this package and in ``datasets/`` never import rclpy.
"""

__version__ = "0.1.0"
