"""The numerical core of esdi_ros: signal fields, dither manifolds, averaging,
dynamics, the digital loop and the offline simulator.

Nothing in this package imports rclpy; the ROS nodes and the offline simulator
call the same functions.

Notation follows Suttner, Ebenbauer, Dashkovskiy, *Extremum seeking with double
integrators in the presence of local extrema* (equation numbers in docstrings):

``psi``      the signal / steady-state output function psi (eqs. 10, 18, 36)
``psi_bar``  its local average over M (eq. 31) or the 1-D kernel average (eq. 15)
``eta``      state of the high-pass filter (eqs. 6d, 22)
``omega_h``  high-pass cut-off (rad/s)
``manifold`` the region M whose boundary the dither curve u traces (Section 4.1)
``epsilon``  time-scale parameter: the dither is u(t/epsilon)
``kappa``    linear damping of the point mass, ``mass`` its mass m, ``mu`` the
             controller's mass estimate (eq. 23)
"""
