# Hidden world for tests/test_identify.py: a slow servo, a noisy drifting sensor at 250 Hz, a soft part.
robot:
  servo: ur-servoj
  cycle_hz: 500.0
  delay_cycles: 8
  lookahead_time: 0.08
  gain: 400.0
sensor:
  noise_force: 2.5
  noise_torque: 0.12
  quant_force: 0.0
  quant_torque: 0.0
  bias_force: [3.0, -2.0, 4.0]
  bias_torque: [0.15, -0.1, 0.05]
  bias_drift_force: 0.05
  bias_drift_torque: 0.004
  sample_rate_hz: 250.0
surface:
  k_e: 12000.0
