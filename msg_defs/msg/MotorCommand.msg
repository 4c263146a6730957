# Armature voltage command to the torque-motor amplifier, volts.
std_msgs/Header header
float64 voltage
