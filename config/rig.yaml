# The hub-beam rig: every number that describes the rig, and nowhere else.
# Source: shared/rig/DATASHEET.md. SI units throughout.
# Sections marked "not characterised" hold the nominal assumptions the
# project uses where the datasheet gives only a range; they are the things
# to identify from data.

beam:                       # each of beams A and B (identical)
  length: 1.000             # L, clamp to tip, m
  height: 0.100             # b, vertical, m
  thickness: 1.64e-3        # h, bending direction, m
  youngs_modulus: 3.41e+10  # E, Pa (34.1 GPa)
  density: 1900.0           # rho, kg/m^3
  clamp_radius: 0.050       # r_h, beam root distance from hub axis, m
  damping_ratio: [0.010, 0.015]   # first / second cantilever mode
  damping_ratio_higher: 0.020     # modes above the second (not characterised; stand-in only)
  point_mass: 0.0271        # m_d, laser diode (A) / balance mass (B), kg
  point_mass_position: 0.900  # x_d, from the clamp, m
  gauge_position: 0.020     # x_g, strain gauge from the clamp, m

hub:
  inertia: 0.2553           # J_h, hub + rotor, beams removed, kg m^2

motor:
  resistance: 4.0           # R, ohm
  torque_constant: 0.80     # K_t, N m/A
  back_emf_constant: 0.80   # K_b, V s/rad
  voltage_limit: 10.0       # amplifier saturation, +/- V
  dac_bits: 12              # over +/- voltage_limit

friction:
  # Nominal law (datasheet): tau = coulomb * tanh(omega / tanh_velocity) + viscous * omega
  coulomb: 0.050            # N m
  viscous: 0.010            # N m s/rad
  tanh_velocity: 0.05       # rad/s
  # Not characterised: the hub at rest. Datasheet ranges for bearings of this type:
  breakaway_ratio_range: [1.1, 1.6]        # break-away torque / Coulomb
  presliding_range: [3.0e-6, 30.0e-6]      # presliding angle before break-away, rad
  # Nominal assumptions (mid-range) used for design where a value is needed:
  breakaway_ratio: 1.35
  presliding: 9.0e-6                       # rad; stiffness k_p = breakaway torque / presliding
  presliding_damping_ratio: 0.05           # of the hub-on-spring motion (not characterised)

sensors:
  rate: 1000.0              # Hz, all sensors sampled synchronously; command zero-order hold
  encoder_counts_per_rev: 86400   # 15 arcsec per count
  strain_full_scale: 200.0e-6     # +/- strain
  strain_bits: 12
  strain_noise_lsb: 0.5           # RMS noise, in LSB
  psd_distance: 10.13             # D, hub axis to PSD, m
  psd_range_radius: 0.010         # effective measuring range: 20 mm diameter circle
  psd_full_scale: 0.010           # +/- m per axis
  psd_bits: 12
  psd_noise_lsb: 1.0              # RMS noise, in LSB

specification:
  coarse_capture_radius: 0.010    # |s| <= 10 mm: spot inside the PSD range
  fine_bound: 50.0e-6             # |s| <= 50 um, held
  hold_window: 5.0                # s, the last part of a run over which the hold is scored

# The plant stand-in: the simulated "real rig" used off the bench. Richer than
# the nominal model: more beam modes, a hysteretic presliding friction law with
# Stribeck break-away, exact line-of-sight geometry. Its friction parameters are
# drawn per seed across the datasheet ranges above unless fixed here.
standin:
  n_modes: 5                # cantilever modes per beam
  friction_law: lugre       # lugre | maxwell | spring | nominal
  v_stribeck: 1.0e-3        # rad/s, Stribeck velocity of the hysteretic law
  substep: 2.0e-4           # s, integration sub-step of the hysteretic law
  geometry: exact           # line of sight: exact | first_order
