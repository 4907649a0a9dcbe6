# Paper Section 4.3, Fig. 4 (right): disk dither of radius a = 1.
# m = kappa = c = omega_H = 1, epsilon = 0.1, q(0) = (-9, 7), eta(0) = 0.
# psi_bar_1 has a single critical point: the mass ends in a circular orbit around the origin.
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
      type: disk
      radius: 1.0             # m
