# Faudzi et al. 2012 (IPA) Fig. 10: closed-loop PI multi-step response in FORCE, from P1's
# Simulink model. Fig. 10: force axis -20 to 120 N, time axis 0-120 s (legend: Output, Input,
# Reference); P1: "some error is observed due to the mechanical friction". The text lost the
# curve, so the staircase is assumed from the axes: 0 N, then 20 N steps up to 100 N every 20 s
# (100 N is within the 120 N that 0.6 MPa gives, Table I).
# The controlled force is P1's eq. 1 from the measured pressures (gauge), F = P2 A2 - P1 A1 in
# P1's letters (our p_a A_a - p_b A_b, + = push). A force loop needs something to push
# against: assumed, the rod rests on its extension end stop (x = 0.2 m), so the net pneumatic
# force is the force on the stop and the piston stays put while the force changes.
scenario:
  description: IPA force multi-step 0-100 N, PI, P1's simulation model (Faudzi 2012 Fig. 10)
  rig: ipa
  duration_s: 120.0              # Fig. 10 time axis: 0-120 s
  mode: force
  reference:
    kind: multi_step
    initial_value: 0.0           # Fig. 10 starts at 0 N
    times_s: [20.0, 40.0, 60.0, 80.0, 100.0]          # assumed: every 20 s (see above)
    values: [20.0, 40.0, 60.0, 80.0, 100.0]           # assumed: 20 N steps to 100 N (Fig. 10's 0-100 N)
  overrides:                     # P1's simulation model, as ipa_step (the reasons are there)
    plant_simulator:
      initial.position_m: 0.200  # assumed: rod on its extension end stop (see above)
      pneumatics.wiring: three_way_per_chamber
      initial.pressure_a_pa: 6.05e+5   # 0 N with chamber b at supply: p_a,g = 0.6 MPa * A_b / A_a
      initial.pressure_b_pa: 7.013e+5
    controller:
      # The LASHIP law (Locateli eq. 6) here, not the complementary one of the position
      # scenarios: at the extension stop the rod-side chamber is only its 1.5e-5 m^3 dead
      # volume, and the complementary law swings it 3-6.7 bar in every PWM period (+-200 N of
      # ripple, the loop cannot hold 20 N). For 0-100 N the LASHIP law keeps valve b energised
      # (u < 0: chamber b at supply, as P1's hardware holds chamber 1) and modulates chamber a,
      # the large one (simulated: 0 N at u ~ -0.45, 100 N at u ~ -0.23, +121 N at u = 0). What
      # remains is the PWM ripple of chamber a, +-15 N at 50 Hz (the force error of ours).
      duty_cycle_law: laship
      # Force-loop PI, error in N. Gains not published; assumed: F changes by ~450 N per unit u
      # around the working point (above), so Kp 0.002 u/N is a loop gain of ~1 and Ki 0.05
      # u/(N s) an integral time of 0.04 s, a few times the chamber's filling time. Kp 0.001-0.005
      # and Ki 0.02-0.1 give the same raw mean error (7.2 N, the ripple; about 0.1 N on the
      # PWM-period means the metrics take, docs/METRICS.md); Ki 0.2 starts to oscillate.
      pid.p: 0.002
      pid.i: 0.05
      pid.antiwindup: none
  paper:
    source: "Faudzi 2012 Fig. 10 (the paper publishes no numbers for it: compare the plots)"
