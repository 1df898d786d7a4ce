description: Plate with an unknown 2 mm step up at s = 0 (the controller believes it flat); 4 mm below nominal.
surface:
  kind: stepped
  origin: [-0.10, 0.45, 0.15]
  step_height: 0.002            # m, unknown to the controller (its nominal surface is flat)
  step_at: 0.0                  # m along the path
  k_e: 20000.0                  # N/m
  damping: 40.0                 # N s/m
  friction: 0.3
  offset: -0.004
  k_e_nominal_factor: 3.0
profiles:
  constant:
    knots: [[0.0, 10.0]]
  variable:                     # hold 10 N, ramp to 20 N, then 15 +- 8 N at 0.25 Hz (within 5-30 N)
    knots: [[0.0, 10.0], [1.5, 10.0], [3.5, 20.0], [4.0, 15.0]]
    sine: {amplitude: 8.0, freq_hz: 0.25, start: 4.0}
default_profile: constant
path:
  s_start: -0.06
  s_end: 0.06
  start_height: 0.02
  approach_speed: 0.01
  approach_depth: 0.01
  dwell: 1.5
  traverse_speed: 0.02
timing:
  duration: 11.0
  control_rate: 500.0
  physics_dt: 0.001
sensor:
  noise_force: 0.2
  noise_torque: 0.005
  quant_force: 0.015
  quant_torque: 0.0003
  bias_force: [0.8, -0.5, 1.2]
  bias_torque: [0.02, -0.01, 0.015]
  lag_ticks: 1
safety:
  force_limit: 120.0
seed: 0
