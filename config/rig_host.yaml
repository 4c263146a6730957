# Parameters of the rig_host process node (hubbeam_ros/runtime/rig_host.py): the graph's 1 kHz path in
# one process. What each value means: hubbeam_ros.runtime.rig_host.HOST_PARAMS.
/**/rig_host:
  ros__parameters:
    internal_decimation: 10   # daq/sample, coarse/cmd, fine/cmd, amplifier/applied over DDS at 100 Hz
    truth_decimation: 10      # plant/truth (simulation only, for scoring) over DDS at 100 Hz: an observer at 1 kHz costs a third of a core
    diagnostics_period: 1.0   # s
    realtime_priority: 50     # SCHED_FIFO priority of the loop thread (as ros2_control); 0: normal scheduling
