<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>esdi_ros</name>
  <version>0.1.0</version>
  <description>Extremum-seeking source seeking with double integrators (Suttner, Ebenbauer,
    Dashkovskiy): numerical core, offline simulator and ROS 2 node graph.</description>
  <maintainer email="esdi@example.org">esdi_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS 2 packages the nodes import (the same names as the Python modules) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <!-- Python distributions with a rosdep key in rosdistro's rosdep/python.yaml.
       python3-numba has rules for Debian and Ubuntu bionic/focal only, none for noble
       (Jazzy's Ubuntu): there rosdep install needs skip-keys python3-numba and pip (README). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- No rosdep key exists for these PyPI distributions (none in rosdistro's rosdep/python.yaml);
       a made-up key would make rosdep install fail, so they are installed with pip (README,
       "Building with colcon"; setup.py install_requires has them):
       pip-only: mcap mcap-ros2-support zstandard lz4 distributed -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
