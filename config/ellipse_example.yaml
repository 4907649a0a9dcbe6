# Source seeking on the signal of eq. (36) with an elliptic dither manifold M (Section 4.1):
# u(tau) = R(0.5 rad) [1.2 cos tau, 0.8 sin tau], A(M) = pi 1.2 0.8 = 3.016 m^2.
# Otherwise the Section 4.3 set-up: m = kappa = c = omega_H = 1, epsilon = 0.1, q(0) = (-9, 7).
# M = -M and psi(-q) = psi(q), so the gradient of psi_bar_M vanishes at the origin.
# Verified with `esdi simulate config/ellipse_example.yaml` (digital loop, h = 5 ms):
# orbit centre (-2.3e-4, 1.1e-4) m after 200 s, i.e. the mass reaches the global maximum
# of psi at the origin and orbits it along the ellipse (RMS radius 1.01 m).
esdi:
  ros__parameters:
    graph: source_seeking
/**:
  ros__parameters:
    sample_rate: 200.0        # Hz; h = 5 ms, 126 samples per dither period 2 pi epsilon
plant:
  ros__parameters:
    mass: 1.0                 # kg
    damping: 1.0              # kappa, kg/s
    initial_position: [-9.0, 7.0]
    initial_velocity: [0.0, 0.0]
    duration: 200.0           # s
    mode: lockstep
sensor:
  ros__parameters:
    use_sim_time: true
    field:
      type: paper_eq36        # eq. (36)
highpass:
  ros__parameters:
    use_sim_time: true
    omega_h: 1.0              # rad/s
    eta0: 0.0
controller:
  ros__parameters:
    use_sim_time: true
    epsilon: 0.1              # s
    c: 1.0
    mu: 1.0                   # kg (= mass: eq. 21)
    manifold:
      type: ellipse
      semi_axes: [1.2, 0.8]   # m
      rotation: 0.5           # rad
