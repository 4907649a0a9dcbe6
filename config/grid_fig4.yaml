# Fig. 4 (right) on a gridded map: config/fig4_disk_a1.yaml with psi = eq. (36) sampled at
# 0.05 m on [-15, 15]^2 (config/maps/fig4_eq36.npz, written by config/maps/make_maps.py) and
# interpolated by the bicubic B-spline (field.type grid). a = 1 converges as with the formula;
# --set controller.manifold.radius=0.5 is trapped at (-1.93, 1.93) as in Fig. 4 (centre).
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
      type: grid                # eq. (36) sampled at 0.05 m (config/maps/make_maps.py)
      file: maps/fig4_eq36.npz
      array: psi
      origin: [-15.0, -15.0]   # m, the centre of cell [0, 0]
      resolution: 0.05        # m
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
