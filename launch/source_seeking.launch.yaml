# ROS 2 launch file (YAML format) of the source_seeking graph (paper Section 4): the nodes of
# esdi_ros/core/graphs.py GRAPHS['source_seeking'], each with the scenario file as its parameter
# file (a scenario file is a ROS 2 parameter file; sections = node names).
#   ros2 launch esdi_ros source_seeking.launch.yaml scenario:=/path/to/scenario.yaml
# The plant waits for the other nodes' readiness reports (plant.wait_for) before step 0 and
# exits after its last step; stop the others with Ctrl-C.  `esdi run` starts the same graph
# without ros2 launch (and checks the file first).  test/test_packaging.py checks this file.
launch:
- arg:
    name: scenario
    default: $(find-pkg-share esdi_ros)/config/fig4_disk_a1.yaml
    description: scenario parameter file of the source_seeking graph (esdi.graph = source_seeking)
- node:
    pkg: esdi_ros
    exec: sensor
    name: sensor
    output: screen
    param:
    - from: $(var scenario)
- node:
    pkg: esdi_ros
    exec: highpass
    name: highpass
    output: screen
    param:
    - from: $(var scenario)
- node:
    pkg: esdi_ros
    exec: controller
    name: controller
    output: screen
    param:
    - from: $(var scenario)
- node:
    pkg: esdi_ros
    exec: plant
    name: plant
    output: screen
    param:
    - from: $(var scenario)
