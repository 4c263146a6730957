# Parameters of the plant_sim node (ROS 2 parameter file; also read by 'hubbeam sim').
# What each value means (type, range, unit): hubbeam_ros.nodes.plant_sim.PARAMS.
/**/plant_sim:
  ros__parameters:
    plant: "hubbeam_ros.rig.standin:make_standin"   # MODULE:FACTORY, FACTORY(rig: dict, seed: int)
    model_file: ""         # a hubbeam diagnose --save-model file: simulate that model instead (hubbeam resim)
    model_structure: "fitted"  # model_file's beams: "fitted" (its 2 modes) or "converged" (8 modes, exact line of sight)
    seed: 0                # hubbeam sim --seed overrides it
    initial_angle: 0.3     # rad; hubbeam sim --initial-angle overrides it
    lockstep: false        # true: publish /clock and wait for each sample's command (use_sim_time graph)
    lockstep_timeout: 1.0  # s of wall time to wait for a sample's command in lock-step (a lost message)
    start_delay: 0.0       # s before the first sample (the launch files give the graph time to connect)
    max_catch_up: 100      # periods: a longer gap between ticks is a clock jump (one period is simulated)
    diagnostics_period: 1.0  # s between the plant's /diagnostics (0: none)
    rig_file: ""           # empty: the package's config/rig.yaml
    physics: "inline"      # real time: "process" runs the plant in a process of its own (the rig layout does)
