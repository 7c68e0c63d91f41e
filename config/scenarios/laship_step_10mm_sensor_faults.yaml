# Fault injection: the sensor faults on the 10 mm step of Locateli Fig. 6 (see laship_step_10mm.yaml
# for the step). The position loop reads only the position transducer, so its faults act on the
# loop and the pressure faults only on what is recorded:
# - frozen 3.2-3.3 s (during the rise): the controller sees the position of 3.2 s for 0.1 s and
#   keeps pushing; the piston runs past where it believes it is;
# - dropout 3.5-3.6 s: no position messages; the controller (sensor-triggered) sends nothing and the
#   valve driver holds the last duty cycles (0.1 s is inside its 0.5 s command timeout);
# - bias +1 mm 5-6 s: the loop settles the READING on the setpoint, so the piston stands 1 mm short
#   of it, and comes back when the bias ends;
# - pressure a: a noise burst of 0.2 bar std, 3-4 s; pressure b: a bias of +0.5 bar, 3-4 s.
scenario:
  description: LASHIP 10 mm step with every sensor fault kind of an analog rig (position frozen, dropped, biased; pressure noise and bias)
  rig: laship
  duration_s: 8.0
  mode: position
  reference: {kind: step, initial_value: 0.070, final_value: 0.080, step_time_s: 3.0}
  faults:
    - {kind: sensor_frozen, target: position, start_s: 3.2, end_s: 3.3}
    - {kind: sensor_dropout, target: position, start_s: 3.5, end_s: 3.6}
    - {kind: sensor_bias, target: position, value: 1.0e-3, start_s: 5.0, end_s: 6.0}
    - {kind: sensor_noise_burst, target: pressure_a, value: 2.0e+4, start_s: 3.0, end_s: 4.0}
    - {kind: sensor_bias, target: pressure_b, value: 5.0e+4, start_s: 3.0, end_s: 4.0}
