# Parameters of the rig_tf_publisher node (ROS 2 parameter file; also read by 'hubbeam sim').
/**/rig_tf_publisher:
  ros__parameters:
    publish_period: 0.02     # s (50 Hz)
    magnification: 1.0       # beam deflection scale in the frames, display only (true size: 1)
    rig_file: ""
