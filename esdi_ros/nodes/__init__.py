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
would send, at a third of the cost per message).

Layers: a node module (``plant``, ``sensor``, ``highpass``, ``controller``, ``recorder``,
``replay``, ``siso_plant``, ``es_controller``, ``field_map``: one per executable, with a
``main``) imports only :mod:`esdi_ros.core` and the shared modules of this package, never
another node module (test/test_layers.py):

=================  =======================================================================
``messages``       QoS profiles, time stamps, the CDR bytes of the data messages,
                   message classes by type name
``callbacks``      ``guarded`` callbacks, the steady clock for timers
``parameters``     parameters declared from the core's table and validated; params files,
                   the scenario among them
``readiness``      the readiness handshake (``ReadyReporter``, ``ReadinessMonitor``)
``pairing``        the controllers' pairing of stamps with signal_hp values
``runtime``        the node base class ``EsdiNode``, the executor, the clean stop, ``main``
``stepping``       the plants' stepping machinery (``SteppingPlant``: plant, siso_plant)
``visual``         what Foxglove / RViz shows: path, dither marker
``status``         status events from the nodes to the launcher
=================  =======================================================================
"""
