# Surface strain at the root gauges of beams A and B (dimensionless).
std_msgs/Header header
float64 strain_a
float64 strain_b
