# Coarse pointing stage (hubbeam_ros/control/coarse.py): a shaped rest-to-rest
# slew + Coulomb feed-forward + LQG on the encoder and the mean strain.
# What each value means (type, range, unit): hubbeam_ros.control.coarse.PARAMS.
# Tuned against the 5-mode stand-in (hysteretic stiction, any seed) and the
# no-stiction stand-in; checked by closed_loop_poles() for the hub free, free
# with the nominal law's low-speed slope, and stuck on springs across the
# datasheet's presliding range (test/test_coarse.py).
/**/coarse_controller:
  ros__parameters:
    slew_time: 3.0                # s, duration of the rest-to-rest reference
    ref_knots: 60                 # knots of the piecewise-linear reference command
    design_modes: 2               # cantilever modes per beam in the design model (the nominal model's)
    # LQR (costs relative to lqr_volt_tol of command)
    lqr_spot_tol: 0.01            # m of line of sight
    lqr_spot_rate_tol: 1.0        # m/s of line of sight
    lqr_hub_tol: 1.0e+9           # rad: no hub weight beyond the line of sight
    lqr_beam_energy_weight: 0.0   # the line of sight already weights the beams
    lqr_volt_tol: 1.0             # V
    lqr_volt_rate_tol: 100.0      # V/s: the command's roll-off (first-order, pole ~ 30 Hz)
    # Kalman filter
    kf_torque_noise: 0.01         # N m sqrt(s), white hub torque
    kf_disturbance_rate: 0.15     # N m / sqrt(s), random-walk disturbance torque (integral action)
    kf_beam_noise: 1.0e-3         # modal force on each modelled beam mode: lets the gauges correct the beams
    kf_encoder_noise: 0.3         # counts RMS (quantisation: 1/sqrt(12) of a count)
    kf_encoder_deadband: 0.0      # counts; 0 = off (a dead band sets up a limit cycle on a hub that never sticks)
    kf_strain_noise: 1.0e-6       # strain RMS: ~20x the gauges' own, keeps the ~20/39 Hz modes out
    # Coulomb feed-forward along the reference
    coulomb_ff_ratio: 1.0         # x rig.coulomb
    coulomb_ff_velocity: 0.001    # rad/s, tanh velocity scale
    # status 'settled'
    settle_angle_tol: 2.0e-4      # rad
    settle_strain_tol: 5.0e-6     # strain
    # timing
    loop_latency: 0.006           # s, sample to motor designed for (whole samples): a lab rig's amplifier and motor lag
                                  # 1-12 ms (issue 8); designed for 6 ms the stage holds across 0-12 ms (bench/robust_sweep.py),
                                  # designed for 0 it goes unstable beyond ~10 ms
    # node wiring (hubbeam_ros/nodes/_stage.py)
    wait_for_applied: false     # lock-step only (sim.launch.py layout:=lockstep sets it): wait for sample k's applied command before k+1
