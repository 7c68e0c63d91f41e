# Fault injection: ipa_step (Faudzi 2012 Fig. 7, Table II; see ipa_step.yaml for every value's source)
# with an encoder dropout of 0.2 s in the middle of the step's rise: from 1.05 s (50 ms after the
# step, the piston at ~0.08 m and moving at ~0.7 m/s) to 1.25 s (past the undisturbed run's peak at
# ~1.21 s). No encoder/position message is published in [1.05, 1.25) s; the chamber pressures and
# the ground truth (piston/state) go on. The node graph's controller samples on the encoder, so it
# sends nothing for 0.2 s and the valve driver holds the last duty cycles (0.2 s is inside the 0.5 s
# command timeout); the ROS-less `simulate` runs the same timeline. The loop is open for 0.2 s
# while the piston runs on.
scenario:
  description: ipa_step with the encoder silent for 0.2 s during the rise (no encoder/position messages)
  rig: ipa
  duration_s: 10.0               # Fig. 7 shows 0-5 s, but Table II's settling time is 5.8 s: 9 s after the step so it can be measured
  mode: position
  reference:
    kind: step
    initial_value: 0.050         # P1's 0 m, shifted +0.05 m (see above)
    final_value: 0.150           # P1's 0.1 m, shifted +0.05 m
    step_time_s: 1.0             # assumed: Simulink's Step block default (step time 1 s); the rig rests under control before it
  overrides:
    plant_simulator:
      initial.position_m: 0.050
      # P1 Fig. 3 (its simulation model) drives both chambers from supply to atmosphere; one
      # 3/2 valve per chamber is that model (valve a: chamber 2 = cap, valve b: chamber 1 = rod).
      pneumatics.wiring: three_way_per_chamber
      initial.pressure_a_pa: 5.16e+5   # the rest pressures of the symmetric law at 50 % duty (simulated), so t = 0 is at rest
      initial.pressure_b_pa: 6.04e+5
    controller:
      # One controller output u drives both valves: the complementary law (valve a (1 + u) / 2,
      # valve b (1 - u) / 2) treats the two chambers alike, as P1's Fig. 3 model does. (The
      # LASHIP law keeps both chambers near supply: for this asymmetric cylinder it then needs
      # u ~ -0.45 at rest, halving the push available to the step: rise time 0.16-0.20 s.)
      duty_cycle_law: symmetric
      # P1 Table III: the simulation's gains are "big" (the hardware's "small"); not published.
      # assumed: Kp 70 u/m (valves fully open down to 14 mm of error: the rise is flow-limited)
      # and Ki 250 u/(m s) with no anti-windup, the default of Simulink's PID block: the integral
      # wound up during the rise carries the piston past the target, which is P1's 35 % overshoot
      # (Table III: "overshoot response high" in simulation). Overshoot grows with Ki / Kp:
      # Ki 200 -> 30 %, 250 -> 37 %, 300 -> 42 % at Kp 70.
      pid.p: 70.0
      pid.i: 250.0
      pid.antiwindup: none
  faults:
    - {kind: sensor_dropout, target: position, start_s: 1.05, end_s: 1.25}
