# Fine pointing stage (hubbeam_ros/control/fine.py): PSD-only. Probe at hand-over,
# micro-step slips, stuck-hub LQG hold on the presliding-spring model; a slow
# free-hub LQG for a rig that does not stick. Declared (types, ranges, units)
# in hubbeam_ros.control.fine.PARAMS.
/**/fine_controller:
  ros__parameters:
    design_model: spring          # spring | nominal (free hub, nominal friction: for comparison)
    design_modes: 2               # cantilever modes per beam in the design models
    target_x: 0.0                 # m, spot target on the PSD
    dac_noise_shaping: true       # first-order error feedback onto DAC levels
    # probe (right after hand-over)
    handover_ramp: 0.02           # s, from the applied command to the new controller's (probe: to 0)
    probe_quiet: 0.6              # s, zero command: the reference rest window before the staircase
    probe_periods: 0.6            # probe level length, stuck-beam 1 Hz periods
    probe_voltage: 0.05           # V, probe staircase step (a fifth of the Coulomb level)
    probe_response_min: 2.0e-6    # m, a level's rest change that counts as a response (fit noise ~0.3 um)
    probe_voltage_max: 1.0        # V, no response up to here: fall back (an amplifier dead band beyond it)
    deadzone_margin: 0.03         # V, compensate the identified dead band less this (probe bias ~+0.02 V; over-compensation is a relay)
    probe_free_threshold: 6.0e-3  # m, spot excursion from the probe's start that marks a free hub (the encoder usually tells first)
    stiffness_limits: [0.25, 4.0] # identified k_p clipped to these times the datasheet range
    # rest measurement
    rest_settle: 0.1              # s
    rest_window_periods: 0.7      # stuck-beam 1 Hz periods per rest window (least squares with the two modes)
    rest_min_valid: 0.5           # fraction of valid PSD samples in a window
    rest_min_samples: 10          # valid samples a rest window needs at least
    # micro-steps
    pulse_width: 0.002            # s
    pulse_voltage_range: [0.5, 8.0]   # V
    table_presliding_fraction: 0.01   # slip table model: nearly rigid stick
    slip_adapt_gain: 0.7
    slip_correction_limits: [0.3, 3.0]
    slip_ratio_limit: 3.0         # a pair's measured/predicted slip clipped to [1/3, 3] before adapting
    slip_adapt_min: 2.0           # adapt only on pairs that predict at least 2 smallest slips
    split_slips_above: 4.5        # smallest slips: a larger total is split into sub-pulses (6.8 Hz cancelled)
    step_lost_periods: 2.0        # stuck-beam periods without a valid PSD reading while stepping: fall back
    ring_tolerance: 5.0e-6        # m
    ring_hold_tolerance: 3.0e-5   # m
    pair_shrink: 0.7              # a pair must leave at most 70 % of its rest error (or of the ringing alone), else hold within reach
    pulse_slip_max: 1.5e-4        # rad
    land_tolerance: 3.0e-5        # m
    land_fraction: 0.5            # of the hold range G0 * clamp
    edge_margin: 1.0e-3           # m
    max_pairs: 12
    # hold LQG (stuck hub on its presliding spring)
    hold_clamp_fraction: 0.8      # of coulomb / motor gain
    hold_spot_tol: 1.0e-5         # m
    hold_volt_tol: 0.02           # V
    hold_integral_hz: 0.1         # Hz
    hold_rolloff_hz: 2.0          # Hz
    hold_rolloff_order: 2
    hold_input_noise: 0.001       # V per sample
    hold_offset_noise: 1.0e-7     # m per sample
    hold_beam_noise: 3.0e-6       # m/s of spot rate per sample (beam disturbance: slips, bumps)
    hold_runoff: 2.0e-4           # m
    hold_error_filter: 0.2        # s, spot-error filter of the run-off detection
    hold_clamp_share: 0.95        # of hold_clamp: on the clamp (averaged over a ringing period)
    hold_clamp_time: 1.0          # s
    # free-hub LQG (nominal model, friction slope coulomb / tanh_velocity)
    free_spot_tol: 1.0e-4         # m
    free_volt_tol: 0.03           # V
    free_integral_hz: 0.15        # Hz
    free_rolloff_hz: 2.0          # Hz
    free_rolloff_order: 2
    free_input_noise: 5.0e-6      # V per sample: a slow estimator (0.3 Hz), a single crossover near 0.27 Hz;
                                  # faster ones left |L| > 1 at 3-5 Hz and relied on the 6.9 Hz mode's phase
    free_volt_limit: 2.0          # V
    # fall-back
    slip_counts: 2                # encoder counts: a stuck hub moved (hold, probe, rest windows)
    runaway_counts: 30            # encoder counts
    lost_time: 0.05               # s
    recover_time: 0.5             # s
    # node wiring (hubbeam_ros/nodes/_stage.py)
    wait_for_applied: false     # lock-step only (sim.launch.py layout:=lockstep sets it): wait for sample k's applied command before k+1
