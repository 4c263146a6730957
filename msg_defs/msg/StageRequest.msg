# What the supervisor asks of a pointing stage at a phase transition.
# A start takes effect from the sample after header.stamp.
std_msgs/Header header
# start or stop.
string action
# coarse or fine.
string stage
# Why (the transition's reason).
string reason
# Encoder hub angle at the transition, rad.
float64 hub_angle
# Command applied over the transition sample, V (a fine start begins from it: bumpless).
float64 u_applied
# Spot target on the PSD, m, and the corresponding hub angle, rad.
float64 target_x
float64 target_angle
