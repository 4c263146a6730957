# One acquisition of the rig's DAQ: every digitised reading of one sample instant.
# header.stamp is the acquisition time (the DAQ's own clock where it has one); the
# drivers publish encoder, strain and psd with this stamp, so that every reading of
# the sample carries it, whichever process publishes it.
std_msgs/Header header
# Sample counter of the DAQ (increments by one per sample period; a gap is a missed sample).
uint64 counter
# Encoder: hub angle as counted, rad.
float64 hub_angle
# Strain gauges after the A/D (dimensionless).
float64 strain_a
float64 strain_b
# PSD after the A/D, m; psd_in_range false: outside the measuring range (x, y NaN).
float64 psd_x
float64 psd_y
bool psd_in_range
