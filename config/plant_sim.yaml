# Parameters of the plant_sim node (ROS 2 parameter file; also read by 'hubbeam sim').
/**/plant_sim:
  ros__parameters:
    plant: "hubbeam_ros.rig.standin:make_standin"   # MODULE:FACTORY, FACTORY(rig: dict, seed: int)
    seed: 0                # hubbeam sim --seed overrides it
    initial_angle: 0.3     # rad; hubbeam sim --initial-angle overrides it
    rig_file: ""           # empty: the package's config/rig.yaml
