# Laser spot position on the position-sensitive detector, metres, sensor frame.
# in_range is false when the spot is outside the measuring range; x and y are then NaN.
std_msgs/Header header
float64 x
float64 y
bool in_range
