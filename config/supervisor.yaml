# Supervisor (hubbeam_ros/control/supervisor.py): phases, hand-over, faults; the
# only publisher of /hubbeam/motor/cmd. What each value means (type, range,
# unit): hubbeam_ros.control.supervisor.PARAMS. The capture radius, the fine
# bound, the amplifier limit and the DAC come from config/rig.yaml.
/**/supervisor:
  ros__parameters:
    autostart: true               # enter COARSE at the first sample
    target_x: 0.0                 # m, initial spot target on the PSD
    # COARSE -> FINE (hysteresis: enter well inside the range, leave only when lost)
    handoff_margin: 0.002         # m: hand off only with |x| <= capture radius - 2 mm
    handoff_samples: 200          # consecutive qualifying samples (0.2 s at 1 kHz)
    handoff_max_hub_motion: 3.0e-4  # rad: encoder span over those samples (~4 counts): hub at rest
    handoff_max_strain: 3.0e-6    # |strain| of either gauge over those samples: beams quiet
    # FINE/HOLD -> COARSE
    lost_samples: 50              # consecutive samples without a PSD reading
    # FINE <-> HOLD (rig.fine_bound)
    hold_settle_time: 1.0         # s within the bound before HOLD
    hold_exit_samples: 50         # consecutive readings outside the bound before FINE again
    # FAULT
    fault_strain: 1.8e-4          # strain (gauges saturate at 2.0e-4)
    fault_hub_travel: 0.8         # rad
    sensor_timeout: 0.02          # s without a fresh sample: encoder -> FAULT, gauges -> BRAKE, PSD -> spot not seen
    coarse_timeout: 20.0          # s in COARSE without a hand-off (0: never)
    # BRAKE: the loop cannot keep its rate (e.g. every node in its own process on a small PC)
    loop_window: 0.5              # s over which the sample rate is judged
    loop_min_rate: 0.7            # brake below 70 % of the nominal 1 kHz
    brake_gain: 2.0               # V per rad/s of hub rate (encoder), opposing it
    brake_max_voltage: 3.0        # V
    brake_rest_rate: 0.002        # rad/s: at rest below this
    brake_rest_time: 0.5          # s below brake_rest_rate: the hub is at rest
    loop_recover_rate: 0.9        # at rest and the loop back above 90 % over loop_window: point again (COARSE)
    loop_recoveries: 3            # at most 3 such recoveries a run; then a brake ends in FAULT
    loop_recover_timeout: 5.0     # s at rest without a recovered loop: FAULT (0 V, latched until reset_fault)
    # the identification experiment (excite service; hubbeam_ros/control/experiment.py)
    excite_unload_time: 3.0       # s: the holding command ramped to 0 V first (a preloaded bearing creeps)
    excite_probe_voltage: 0.03    # V: the probe's sine about 0 V (a tenth of break-away or less)
    excite_probe_period: 10.0     # s: ten times the first beam mode's period (the beams follow the hub)
    excite_probe_cycles: 3        # cycles of the probe
    excite_guard: 1.0e-3          # m: the probe ends if the spot moves this far (the hub slipped)
    excite_clusters: [-0.0072, 0.0, 0.0072]   # m: clusters of rests at the PSD's ends and centre
    excite_cluster_half: 4.5e-4   # m: first rests at centre +/- 0.45 mm (one encoder count is 0.74 mm of spot)
    excite_bisections: 5          # rests per cluster closing in on its count boundary (to ~30 um)
    excite_settle_time: 0.6       # s held within 50 um: a rest point (hub stuck, beams quiet)
    excite_move_time: 10.0        # s: longest time for one move
    # node wiring (hubbeam_ros/nodes/supervisor.py)
    status_decimation: 10         # pointing/status every 10 samples (100 Hz) and at each phase change
    diagnostics_period: 1.0       # s between /diagnostics messages
    request_resend: 0.02          # s: a start request the stage has not acted on by then is sent again
