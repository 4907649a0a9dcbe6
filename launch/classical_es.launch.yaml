# ROS 2 launch file (YAML format) of the classical_es graph (paper Section 3): the nodes of
# esdi_ros/core/graphs.py GRAPHS['classical_es'], each with the scenario file as its parameter
# file (a scenario file is a ROS 2 parameter file; sections = node names).
#   ros2 launch esdi_ros classical_es.launch.yaml scenario:=/path/to/scenario.yaml
# The plant (siso_plant) waits for the other nodes' readiness reports (siso_plant.wait_for)
# before step 0 and exits after its last step; stop the others with Ctrl-C.  `esdi run` starts
# the same graph without ros2 launch.  test/test_packaging.py checks this file.
launch:
- arg:
    name: scenario
    default: $(find-pkg-share esdi_ros)/config/fig3_decay.yaml
    description: scenario parameter file of the classical_es graph (esdi.graph = classical_es)
- node:
    pkg: esdi_ros
    exec: highpass
    name: highpass
    output: screen
    param:
    - from: $(var scenario)
- node:
    pkg: esdi_ros
    exec: es_controller
    name: es_controller
    output: screen
    param:
    - from: $(var scenario)
- node:
    pkg: esdi_ros
    exec: siso_plant
    name: siso_plant
    output: screen
    param:
    - from: $(var scenario)
