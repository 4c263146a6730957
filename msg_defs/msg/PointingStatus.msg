# State of the pointing supervisor.
std_msgs/Header header
# Current phase, lower-case name (e.g. idle, coarse, capture, fine, hold, fault).
string phase
# Human-readable detail on the phase or the last transition.
string detail
# Last PSD spot x reading, m (NaN when not valid).
float64 spot_x
# True when the last PSD reading is in range.
bool spot_valid
# True when the spot is within the pointing specification.
bool in_spec
# Last encoder hub angle, rad.
float64 hub_angle
# Voltage sent to the amplifier, V.
float64 command
# Time spent in the current phase, s.
float64 phase_time
# Spot target on the PSD (x), m.
float64 target_x
# The stage driving the motor: coarse, fine, or empty.
string active_stage
# The fine stage's mode (probe, step, hold, free, fallback, ...), empty when inactive.
string fine_mode
