# A measured-map example: a ROS map-server map (config/maps/two_sources.yaml + .pgm, written by
# config/maps/make_maps.py) with a strong narrow source (1.0 at (4, 3), width 1 m), a weaker
# broad one (0.6 at (-3, -3), width 2.2 m) and a ridge (0.3 along y = 3.5 from x = -6 to 1.5,
# width 0.35 m) on a broad background (0.1, width 8 m). From q(0) = (0, 2): a <= 0.75 ends at
# the weak source, a = 0.875 .. 1 on the ridge's end, a = 1.125 .. 2.375 at the strong one,
# a >= 2.625 at the weak one again (README, "Signal fields from data").
# initial_velocity = u'(0)/epsilon = (0, a/epsilon): the mass starts on the dither's orbit;
# from rest it would first drift ~ (a/epsilon)(m/kappa) = 10 a m (set it with the radius).
esdi:
  ros__parameters:
    graph: source_seeking
/**:
  ros__parameters:
    sample_rate: 200.0        # Hz
plant:
  ros__parameters:
    mass: 1.0                 # kg
    damping: 1.0              # kappa, kg/s
    initial_position: [0.0, 2.0]
    initial_velocity: [0.0, 15.0]   # m/s, = (0, radius/epsilon)
    duration: 200.0           # s
    mode: lockstep
sensor:
  ros__parameters:
    use_sim_time: true
    field:
      type: grid
      file: maps/two_sources.yaml   # map-server YAML: its own origin and resolution (0.1 m)
      value_min: 0.0                # signal of grey level 0
      value_max: 1.25               # signal of grey level 65535 (make_maps.TWO_SOURCES_MAX)
      outside: error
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
    mu: 1.0                   # kg
    manifold:
      type: disk
      radius: 1.5             # m
