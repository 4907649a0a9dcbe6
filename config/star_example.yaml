# Source seeking on the signal of eq. (36) with a star-shaped dither manifold M (Section 4.1):
# u(phi) = r(phi) [cos phi, sin phi], r(phi) = 1 + 0.2 cos(4 phi) m (four petals).  The
# curve has the harmonics 1, 5 and -3 of tau = phi, so its fastest component has the period
# 2 pi epsilon / 5 = 0.126 s: 25 samples at h = 5 ms (the loader requires >= 20).
# Otherwise the Section 4.3 set-up: m = kappa = c = omega_H = 1, epsilon = 0.1, q(0) = (-9, 7).
# M = -M and psi(-q) = psi(q), so the gradient of psi_bar_M vanishes at the origin (a star
# with odd harmonics of r, e.g. r = 1 + 0.15 cos 3 phi, is not symmetric and its psi_bar_M
# peaks 0.11 m away from the origin).
# Verified with `esdi simulate config/star_example.yaml` (digital loop, h = 5 ms):
# orbit centre (-1.3e-4, 2.7e-4) m after 200 s: the mass reaches the global maximum of psi at
# the origin and orbits it along the star (RMS radius 1.005 m).
esdi:
  ros__parameters:
    graph: source_seeking
/**:
  ros__parameters:
    sample_rate: 200.0        # Hz; h = 5 ms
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
      type: star
      radius: 1.0             # m, mean radius r0
      fourier_cos: [0.0, 0.0, 0.0, 0.2]   # m: r = 1 + 0.2 cos(4 phi)
      fourier_sin: [0.0]
