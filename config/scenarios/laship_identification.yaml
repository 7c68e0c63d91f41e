scenario:
  description: LASHIP calibration excitation, open loop (draft)
  rig: laship
  duration_s: 15.0
  mode: open_loop
  reference:
    kind: multi_step
    initial_value: 0.0
    times_s: [0.3, 0.8, 1.2, 2.7, 3.2, 4.2, 4.7, 11.8, 12.2, 13.2, 13.6]
    values: [-1.0, 0.0, 1.0, 0.0, -1.0, 0.0, 1.0, 0.0, -0.5, 0.0, -1.0]
  overrides:
    plant_simulator:
      initial.position_m: 0.0
