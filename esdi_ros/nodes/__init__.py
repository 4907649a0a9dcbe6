"""The ROS 2 nodes of esdi_ros: thin rclpy adapters over :mod:`esdi_ros.core`.

Source-seeking graph (issue 3; each node its own process, ``python -m esdi_ros.nodes.<name>``
or the console script ``<name>``)::

    plant --position--> sensor --signal--> highpass --signal_hp--> controller --force--> plant
      \\--/clock, velocity      (eta)            ^--position (stamps)--/

Every message of sample k carries (or, for std_msgs/Float64, belongs to) t_k = k h.
Each message triggers exactly one call of the core's step function for that node
(:mod:`esdi_ros.core.digital`), in the order of the offline simulator, so a lockstep run
reproduces ``esdi simulate`` bit for bit.  The four data types travel as CDR bytes that
:mod:`esdi_ros.core.cdr` encodes and decodes (raw publish and subscribe: the bytes rclpy
would send, at a third of the cost per message).  Shared pieces: :mod:`esdi_ros.nodes.common`.
"""
