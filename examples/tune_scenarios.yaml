# Scenarios for `hubbeam tune --scenarios examples/tune_scenarios.yaml` (hubbeam_ros/runtime/tune.py).
# Each is one closed-loop run of the graph: the seed draws the stand-in's friction and the
# sensor noise; `plant:` a factory MODULE:FACTORY, `model_file:` a hubbeam diagnose
# --save-model file. The search sees only `train`; `held_out` is scored for the start and
# the chosen parameters and reported apart (an overfit shows there).
duration: 16.0        # s of rig time per run
command_limit: 8.0    # V: a run whose largest command exceeds this is infeasible
budget: [12, 6]       # candidates: 12 in a Latin hypercube over the box, then 6 about the best
train:
  - {seed: 1, initial_angle: 0.30}
  - {seed: 2, initial_angle: -0.25}
  - {seed: 3, initial_angle: 0.10, plant: "hubbeam_ros.rig.standin:make_imperfect_standin"}
held_out:
  - {seed: 11, initial_angle: -0.35}
  - {seed: 12, initial_angle: 0.20}
  - {seed: 13, initial_angle: -0.05, plant: "hubbeam_ros.rig.standin:make_imperfect_standin"}
search:               # NODE.PARAM: {low, high[, log: true][, integer: true]} (omit: the default knobs)
  coarse_controller.slew_time: {low: 2.0, high: 5.0}
  coarse_controller.lqr_spot_tol: {low: 0.003, high: 0.03, log: true}
  supervisor.handoff_samples: {low: 100, high: 300, integer: true}
  fine_controller.hold_spot_tol: {low: 3.0e-6, high: 3.0e-5, log: true}
  fine_controller.hold_volt_tol: {low: 0.005, high: 0.08, log: true}
  fine_controller.hold_integral_hz: {low: 0.05, high: 0.5, log: true}
  fine_controller.hold_input_noise: {low: 3.0e-4, high: 3.0e-3, log: true}
