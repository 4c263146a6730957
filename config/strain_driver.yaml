# Parameters of the strain_driver node (ROS 2 parameter file; also read by 'hubbeam sim').
/**/strain_driver:
  ros__parameters:
    source: truth        # 'truth' in simulation (plant/truth); 'daq' on the bench (daq/sample)
    seed: 0              # sensor-noise seed (hubbeam sim --seed overrides it)
    rig_file: ""         # empty: the package's config/rig.yaml
