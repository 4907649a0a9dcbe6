# ROS map-server map written by make_maps.py: two sources and a ridge (16-bit PGM).
# The origin is the lower-left corner of the lower-left pixel; pixel centres are at
# -10 .. 10 m every 0.1 m.
image: two_sources.pgm
resolution: 0.1
origin: [-10.05, -10.05, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
