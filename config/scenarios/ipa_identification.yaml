scenario:
  description: IPA calibration excitation, open loop (draft)
  rig: ipa
  duration_s: 6.0
  mode: open_loop
  reference:
    kind: multi_step
    initial_value: 0.0
    times_s: [0.3, 0.6, 1.0, 1.5, 2.0, 2.05, 2.5, 2.55, 3.0, 3.5, 4.0, 4.5, 5.0, 5.1]
    values: [1.0, 0.0, -1.0, 0.0, 1.0, 0.0, -1.0, 0.0, 0.5, 0.0, -0.5, 0.0, 1.0, 0.0]
