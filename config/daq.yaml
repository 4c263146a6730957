# Parameters of the daq node (the bench): the one acquisition per sample.
# What each value means: hubbeam_ros.nodes.daq.PARAMS.
/**/daq:
  ros__parameters:
    source: "hubbeam_ros.rig.sim_daq:make_sim_daq"   # the lab's DAQ MODULE:FACTORY[,key=value...]
    diagnostics_period: 1.0
    rig_file: ""
