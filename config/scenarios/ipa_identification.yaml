# IPA calibration run (docs/CALIBRATION.md): an open-loop excitation for `pneumatic-rig
# identify` on the IPA rig as shipped (the hardware: inlet valve a and outlet valve b on chamber
# a, the cap side; chamber b held at supply; encoder and one pressure sensor, Faudzi et al. P1).
# P1's Fig. 5 excites its model with a multisine; an open-loop cylinder integrates its input,
# so a multisine walks the piston into the stops (ipa_open_loop_multisine). This run uses the
# stops on purpose: full strokes, pulses and holds, each once, from mid-stroke.
#
# Open loop: u is the reference, through P1's valve table (ipa law: u > 0 opens the inlet for
# a fraction u of each 20 ms PWM period, u < 0 the outlet, 0 closes both: chamber a sealed).
#   0.0-0.3  u =  0   sealed at mid-stroke: the start state
#   0.3-0.6  u = +1   inlet open: ~0.37 m/s to the stop at L (inlet orifice: supply_orifice of
#                     valve a), then chamber a fills at the stop
#   0.6-1.0  u =  0   sealed at the stop
#   1.0-1.5  u = -1   outlet open: ~0.65 m/s to the stop at 0 (outlet orifice of valve b), then
#                     chamber a exhausts into its dead volume alone (V_A0)
#   1.5-2.0  u =  0   sealed at ambient pressure
#   2.0-2.05 u = +1   a 50 ms fill of V_A0 from ambient: dead volume and inlet orifice; breakaway
#                     at F_S+; sealed again, the air spring stops the piston where friction
#                     holds it (~12 mm)
#   2.5-2.55 u = -1   a 50 ms exhaust: breakaway at F_S-, back to the stop
#   3.0-3.5  u = +0.5 PWM at 50 %: extension at a medium speed (friction and flow together)
#   4.0-4.5  u = -0.5 PWM at 50 %: retraction
#   5.0-5.1  u = +1   a 100 ms fill from the stop: breakaway, ~35 mm
scenario:
  description: IPA calibration excitation, open loop (strokes to both stops, pulses, holds)
  rig: ipa
  duration_s: 6.0                # the events above; the IPA is fast (a stroke in ~0.3 s)
  mode: open_loop
  reference:                     # u itself (dimensionless)
    kind: multi_step
    initial_value: 0.0
    times_s: [0.3, 0.6, 1.0, 1.5, 2.0, 2.05, 2.5, 2.55, 3.0, 3.5, 4.0, 4.5, 5.0, 5.1]
    values: [1.0, 0.0, -1.0, 0.0, 1.0, 0.0, -1.0, 0.0, 0.5, 0.0, -0.5, 0.0, 1.0, 0.0]
