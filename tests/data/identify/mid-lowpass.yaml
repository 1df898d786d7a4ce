# Hidden world for tests/test_identify.py: a medium servo, a low-passed sensor, a medium part.
robot:
  servo: ur-servoj
  cycle_hz: 500.0
  delay_cycles: 5
  lookahead_time: 0.05
  gain: 600.0
sensor:
  noise_force: 0.9
  noise_torque: 0.03
  quant_force: 0.02
  quant_torque: 0.0005
  bias_force: [1.5, 1.0, -2.0]
  bias_torque: [0.05, 0.02, -0.03]
  bandwidth_hz: 60.0
surface:
  k_e: 40000.0
# a heavier tool with its centre of mass off the axis (the grinder: 1.35 kg at (1.2, 0, 71.2) mm)
tool:
  mass: 2.1
  com: [0.006, -0.004, 0.085]
