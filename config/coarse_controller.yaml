# Coarse pointing stage (hubbeam_ros/control/coarse.py): shaped rest-to-rest
# slew + Coulomb feed-forward + LQG on encoder and mean strain.
# Declared (types, ranges, units) in hubbeam_ros.control.coarse.PARAMS.
/**/coarse_controller:
  ros__parameters:
    slew_time: 3.5                # s, duration of the rest-to-rest reference
    ref_knots: 60                 # knots of the piecewise-linear reference command
    design_modes: 2               # cantilever modes per beam in the design model
    lqr_spot_tol: 0.01            # m
    lqr_spot_rate_tol: 0.1        # m/s
    lqr_hub_tol: 1.0e+9           # rad (no extra hub weight beyond the spot)
    lqr_beam_energy_weight: 0.0
    lqr_volt_tol: 1.0             # V
    kf_torque_noise: 0.01         # N m sqrt(s)
    kf_disturbance_rate: 0.05     # N m / sqrt(s)
    kf_beam_noise: 0.0
    kf_encoder_noise: 0.3         # counts RMS
    kf_encoder_deadband: 0.5      # counts (half-width)
    kf_strain_noise: 1.0e-6       # strain RMS
    lqr_volt_rate_tol: 300.0      # V/s
    coulomb_ff_ratio: 1.0
    coulomb_ff_velocity: 0.005    # rad/s
    settle_angle_tol: 2.0e-4      # rad
    settle_strain_tol: 5.0e-6
