# Hidden world for tests/test_identify.py: a fast servo, a quiet sensor, a stiff part.
# Different from every built-in profile (cfpc_mj/scene/scenario.py ROBOT_PROFILES, SENSOR_PROFILES).
robot:
  servo: ur-servoj
  cycle_hz: 500.0
  delay_cycles: 2
  lookahead_time: 0.03
  gain: 2000.0
sensor:
  noise_force: 0.08
  noise_torque: 0.002
  quant_force: 0.005
  quant_torque: 0.0001
  bias_force: [0.5, -0.3, 0.9]
  bias_torque: [0.01, -0.02, 0.01]
  bandwidth_hz: 150.0
surface:
  k_e: 80000.0
