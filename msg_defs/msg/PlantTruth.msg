# Noise-free physical values of the plant stand-in, simulation only.
# What the plant is, before any sensor model (counts, A/D resolution, range, noise).
# Never an input of a controller or of the diagnosis; recorded for evaluation.
std_msgs/Header header
# Hub angle, rad, and hub rate, rad/s (datasheet sign convention).
float64 hub_angle
float64 hub_rate
# Surface strain at the root gauges of beams A and B (dimensionless).
float64 strain_a
float64 strain_b
# True laser spot position on the PSD plane, m, sensor frame (also outside its range).
float64 spot_x
float64 spot_y
# True when the hub is stuck (static friction holds it).
bool hub_stuck
