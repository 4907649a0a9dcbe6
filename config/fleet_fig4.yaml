# Paper Section 4.3, Fig. 4 (centre and right) as one fleet: two robots side by side from
# q(0) = (-9, 7), m = kappa = c = omega_H = 1, epsilon = 0.1, one field psi of eq. (36) and
# one simulated time.  Robot a05 dithers on the disk of radius 1/2: psi_bar_{1/2} keeps local
# maxima and a05 is trapped at (-1.93, 1.93).  Robot a1 dithers on the disk of radius 1:
# psi_bar_1 has one critical point and a1 ends in a circular orbit around the source.
# Sections name the robots' nodes as rcl does: /** (every node), /**/<node> (that node of
# every robot), /<robot>/<node> (one robot's node).
esdi:
  ros__parameters:
    graph: source_seeking
    robots: [a05, a1]
/**:
  ros__parameters:
    sample_rate: 200.0        # Hz; h = 5 ms, 126 samples per dither period 2 pi epsilon
/**/plant:
  ros__parameters:
    mass: 1.0                 # kg
    damping: 1.0              # kappa, kg/s
    initial_position: [-9.0, 7.0]
    initial_velocity: [0.0, 0.0]
    duration: 200.0           # s
    mode: lockstep
/**/sensor:
  ros__parameters:
    use_sim_time: true
    field:
      type: paper_eq36        # eq. (36)
/**/highpass:
  ros__parameters:
    use_sim_time: true
    omega_h: 1.0              # rad/s
    eta0: 0.0
/**/controller:
  ros__parameters:
    use_sim_time: true
    epsilon: 0.1              # s
    c: 1.0
    mu: 1.0                   # kg (= mass: eq. 21)
/a05/controller:
  ros__parameters:
    manifold:
      type: disk
      radius: 0.5             # m
/a1/controller:
  ros__parameters:
    manifold:
      type: disk
      radius: 1.0             # m
