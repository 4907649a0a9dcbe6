"""esdi_ros: extremum-seeking source seeking with double integrators on ROS 2.

``esdi_ros.core`` holds all of the mathematics (numpy/scipy, no rclpy);
``esdi_ros.nodes`` are thin rclpy adapters over it; ``esdi_ros.cli`` is the
``esdi`` command (simulate, run, figures, ...).
"""

__version__ = '0.1.0'
