# Parameters of the amplifier_driver node: the only writer of the DAC.
# What each value means (type, range, unit): hubbeam_ros.nodes.amplifier_driver.PARAMS.
# The voltage limit is the rig's (config/rig.yaml, motor.voltage_limit).
/**/amplifier_driver:
  ros__parameters:
    sink: topic            # 'topic' in simulation; MODULE:FACTORY[,key=value...] of the DAC on the bench
    command_deadline: 0.02 # s: a command older than this becomes 0 V at the amplifier
    watchdog_period: 0.005 # s between checks of the command age (with playout: at most the sample period)
    playout_latency: 0.0   # s: 0 writes each command as it arrives; > 0 writes sample t_k's at t_k + this
                           # (a 1 kHz path over DDS hops: a constant latency, the controllers' loop_latency)
    slew_limit: 0.0        # V/s, 0: none (the fine stage's micro-step pulses need full steps)
    diagnostics_period: 1.0
    rig_file: ""
    motor_publishers: supervisor   # only these nodes' motor/cmd reaches the DAC (others refused and reported)
