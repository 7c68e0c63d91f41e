# LASHIP calibration run (docs/CALIBRATION.md): an open-loop excitation for `pneumatic-rig
# identify`, chosen so that friction, flow and volume parameters all show in the readings
# (position and both chamber pressures). Locateli et al. (P2) identified their valves on
# ISO 6358 benches and give no such run; this one is ours.
#
# Open loop: u is the reference itself, through P2's duty-cycle law (eq. 6: u = +1 exhausts
# chamber b fully, -1 chamber a, 0 keeps both at supply). u is held at 0 or +-1 for most of the
# run: the valves then do not switch, so each event (a breakaway, an end stop, a refill) happens
# once, at an instant that moves smoothly with the parameters. Slow PWM steps (|u| ~ 0.25: stick-
# slip at ~3 mm/s, one slip per 33 ms period) were tried and dropped: the number of slips jumps
# with the friction value, and the least-squares landscape became rough (local minima).
#
# What each phase shows (piston starting at rest against the stop at x = 0):
#   0.0-0.3  u =  0   at rest, both chambers at supply: the start state (position, pressures)
#   0.3-0.8  u = -1   chamber a exhausts against the stop, its volume = the dead volume V_A0:
#                     the decay rate is the meter-out conductance / V_A0
#   0.8-1.2  u =  0   chamber a refills through the check-valve path into V_A0: a second time
#                     constant, which separates V_A0 from the meter-out conductance
#   1.2-2.7  u = +1   chamber b exhausts: breakaway when p_a A - p_b A passes F_S+ (static
#                     friction, positive), then ~21 mm/s set by the meter-out conductance of b;
#                     the acceleration shows the moving mass (weakly: 2 kg beside kN)
#   2.7-3.2  u =  0   both pressurised again: the piston decelerates and sticks
#   3.2-4.2  u = -1   breakaway at F_S- (static friction, negative), ~24 mm/s set by meter-out a
#   4.2-4.7  u =  0   sticks
#   4.7-11.8 u = +1   a full stroke to the stop at x = L (the shipped rig reaches it at ~11.4 s;
#                     a rig with slower meter-out may not): near it chamber b's
#                     volume is mostly V_B0, and at the stop b exhausts into V_B0 alone
#  11.8-12.2 u =  0   chamber b refills into V_B0 (check-valve path)
#  12.2-13.2 u = -0.5 PWM at 50 %: retraction at a medium 7-9 mm/s (the friction curve there)
#  13.2-13.6 u =  0   sticks
#  13.6-15.0 u = -1   breakaway at F_S- again, accelerating retraction
scenario:
  description: LASHIP calibration excitation, open loop (steps to both end stops, breakaways both ways)
  rig: laship
  duration_s: 15.0               # one stroke at ~24 mm/s (6.7 s) plus the events above
  mode: open_loop
  reference:                     # u itself (dimensionless)
    kind: multi_step
    initial_value: 0.0
    times_s: [0.3, 0.8, 1.2, 2.7, 3.2, 4.2, 4.7, 11.8, 12.2, 13.2, 13.6]
    values: [-1.0, 0.0, 1.0, 0.0, -1.0, 0.0, 1.0, 0.0, -0.5, 0.0, -1.0]
  overrides:
    plant_simulator:
      # At the stop the start cannot creep: the first millisecond (both valves de-energised until
      # the first command) drops the small chamber a most, pressing the piston into the stop. At
      # mid-stroke that millisecond tips a piston balanced at zero net force past static friction.
      initial.position_m: 0.0
