# The command a pointing stage (coarse or fine) proposes for one sample.
# Only the supervisor turns a stage command into /hubbeam/motor/cmd.
std_msgs/Header header
# Proposed armature voltage, V.
float64 voltage
# The stage: coarse or fine.
string stage
# The stage's internal mode (e.g. slew, probe, step, hold, free, fallback).
string mode
