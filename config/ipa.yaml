# IPA rig (Faudzi, Osman, Rahmat, Mustafa, Azman, Suzumori 2012: "Nonlinear mathematical model of
# an intelligent pneumatic actuator (IPA) systems: position and force controls"; P1 below).
# ROS 2 parameter file: use it as it is with
#   ros2 run pneumatic_rig plant_simulator --ros-args --params-file config/ipa.yaml
# SI units, absolute pressures. Every value names its source, or says `assumed:` and why. P1 gives
# only the geometry, k, T, the encoder pitch and the supply (Table I, §I-II); it publishes no
# mass, friction, valve size, dead volume, PWM period or gain, so those are assumed here, sized
# so that the simulated step reproduces P1 Fig. 7 / Table II (scenario ipa_step).
#
# Letters. Chamber a = P1's chamber 2 = the CAP side: full bore, it grows with x, so x > 0 is
# extension (our x runs from the cap end, 0 .. 0.2 m). SIGN CONVENTION (docs/YOUR_CYLINDER.md): x = 0
# at the cap end, x > 0 extends the rod, chamber a (cap) grows with x. It is the regulated chamber of the
# hardware and the one with the pressure sensor. Chamber b = P1's chamber 1 = the ROD side
# (annulus), held at the supply pressure in the hardware. Valve a = P1's valve 1 (the inlet of
# chamber 2), valve b = P1's valve 2 (its outlet).
#
# Which chamber is which follows from P1's own numbers: "max force at 0.6 MPa 120 N" is 0.6 MPa
# times the ROD cross-section (pi/4 * 16^2 mm^2 = 2.01e-4 m^2 -> 121 N), not times the 40 mm bore
# (754 N). That is the net force with BOTH chambers at 0.6 MPa gauge, F = p_g (A_cap - A_annulus)
# = p_g A_rod: chamber 1 (rod side) at the constant 0.6 MPa and chamber 2 (cap side) regulated
# 0-0.6 MPa, the "max force" being the push with chamber 2 at supply. With the regulated chamber
# on the rod side the largest push would be 754 N.
/**:
  ros__parameters:
    cylinder:
      stroke_m: 0.200              # P1 Table I: rod stroke L = 200 mm (KOGANEI HA twin-port, 40 x 200)
      piston_area_a_m2: 1.2566e-3  # P1 Table I: bore 40 mm, cap side pi/4 * 0.040^2 (chamber 2)
      piston_area_b_m2: 1.0556e-3  # P1 Table I: annulus pi/4 * (0.040^2 - 0.016^2), rod 16 mm (chamber 1)
      dead_volume_a_m3: 1.0e-5     # assumed: cap-end port and cushion, ~8 mm of bore; the valves sit on the cylinder end (P1 §I, Fig. 1), so no hose
      dead_volume_b_m3: 1.5e-5     # assumed: rod-end cushion plus the twin-port cylinder's internal passage from the head to the rod end
    # P1: "constant air pressure to chamber 1 at 0.6 MPa". Taken as GAUGE: 0.6 MPa + 101325 Pa.
    # (1) the 120 N of Table I is 0.6 MPa x A_rod only as a gauge pressure (absolute 0.6 MPa
    # against the atmosphere on the rod would give 0.6e6 A_cap - 0.6e6 A_annulus - 0.101e6 A_rod =
    # 100 N); (2) P1's force estimate (eq. 1) takes P1 as a "constant 0.6 MPa" and reads P2 from a
    # gauge sensor, so both are gauge figures; (3) 0.6 MPa is the usual gauge rating of shop air.
    supply_pressure_pa: 7.013e+5
    ambient_pressure_pa: 101325.0  # assumed: standard atmosphere (Table I leaves P_a's value blank)

/**/plant_simulator:
  ros__parameters:
    integration_step_s: 5.0e-5     # assumed: as LASHIP's (P1 names no step); the kernel sub-steps the pressures as the 1e-5 m^3 volumes need
    publish_rate_hz: 1000.0        # assumed: 1 kHz sensor sampling, the node suite's default
    # assumed: the paper samples no supply (P1 Table I: a regulated 0.6 MPa); a regulator's output
    # moves over tens of ms, so a supply transducer at 100 Hz (a common industrial output
    # rate) is enough and shows a supply fault within 10 ms.
    supply_rate_hz: 100.0          # assumed (see above); the loop's topics keep publish_rate_hz
    # piston/state (ground truth) at every sample (0): the encoder's quantisation and the
    # force-mode metrics (its effort) are read against it sample by sample.
    state_rate_hz: 0.0
    seed: 1                        # pressure-noise seed: the same seed gives the same run
    gas:
      gas_constant_j_per_kg_k: 287.0      # assumed: dry air (Table I's R row lost its value; "ISO 6358" there)
      heat_capacity_ratio: 1.4            # P1 Table I: k = 1.4
      polytropic_index: 1.4               # P1 eq. 4: k in both terms, adiabatic chambers
      temperature_k: 294.5                # P1 Table I: T = 294.5 K
    load:
      # assumed: piston (aluminium, with seals, ~0.1 kg) + 16 mm steel rod of ~0.28 m (0.44 kg) +
      # the guide rod carrying the code strip. P1 eq. 3 has a load mass M_L but Table I gives none
      # and F_a = 0, so no load: 0.5 kg. (The step of Fig. 7 is flow-limited: 0.3-1 kg change its
      # figures by < 2 %.)
      moving_mass_kg: 0.5
      external_force_n: 0.0        # P1 Table I: "ambient force" F_a = 0 N
    pneumatics:
      # The hardware (P1 §II, Fig. 2): two 2/2 valves on chamber 2 only (valve 1 inlet, valve 2
      # outlet), chamber 1 held at the supply. P1's Simulink model (Fig. 3) instead drives both
      # chambers (m(Ps,P1), m(P1,Pa), m(Ps,P2), m(P2,Pa)); the scenarios reproducing P1's
      # simulation figures override this with three_way_per_chamber (see config/scenarios/ipa_*.yaml).
      wiring: inlet_outlet_chamber_a
      flow_law: orifice              # P1 eq. 8-10 (Sanville / Richer-Hurmuzlu orifice)
      laminar_ratio: 0.999           # assumed: linear segment for p2/p1 > 0.999 (the orifice law's slope is infinite at 1)
    # Valves: P1's miniature 2/2 valves; no size given (P1 eq. 9: Av = pi/4 X^2 with X = Cv u, Cv unknown).
    # assumed: Cf = 0.8 (sharp-edged small orifice, 0.6-0.85) and 2.5 mm. Reason: the rise time of
    # Fig. 7 (0.109 s for 10-90 % of a 0.1 m step) needs ~0.73 m/s, and the piston's speed is capped
    # by the choked exhaust of the shrinking chamber, whose VOLUME flow is fixed by the orifice:
    # Cf pi/4 d^2 C1 sqrt(T) R = 0.73 m/s x 1.056e-3 m^2 -> Cf d^2 = 4.9e-6 m^2 -> d = 2.5 mm at Cf 0.8.
    # Simulated: d = 2.5 mm gives 0.110 s; 2.0 mm gives ~0.18-0.23 s. That is at the large end for
    # miniature valves (0.5-2.5 mm): P1's simulation is faster than its hardware (Table III:
    # the hardware's contraction movement "delay"), as a smaller real orifice would make it.
    valve_a:                       # P1 valve 1: inlet of chamber 2 (hardware); chamber a's 3/2 valve in three_way_per_chamber
      discharge_coefficient: 0.8           # assumed (see above)
      supply_orifice_diameter_m: 2.5e-3    # assumed (see above)
      exhaust_orifice_diameter_m: 2.5e-3   # assumed: same orifice both ways (used in three_way_per_chamber only)
      opening_delay_s: 0.0         # assumed: ideal valve, as P1's model (no valve dynamics in eq. 8-10)
      closing_delay_s: 0.0
      switching_time_s: 0.0
    valve_b:                       # P1 valve 2: outlet of chamber 2 (hardware); chamber b's 3/2 valve in three_way_per_chamber
      discharge_coefficient: 0.8           # assumed, as valve a
      supply_orifice_diameter_m: 2.5e-3    # assumed, as valve a (used in three_way_per_chamber only)
      exhaust_orifice_diameter_m: 2.5e-3   # assumed, as valve a
      opening_delay_s: 0.0
      closing_delay_s: 0.0
      switching_time_s: 0.0
    # Friction: P1 eq. 3 has a viscous beta x' and a Coulomb F_f, values not given. Written with
    # the stick-slip keys: curve [c0, c1, c2] = [Coulomb, beta, 0]; static friction above it.
    # assumed, plausible for a 40 mm bore with standard seals: breakaway 50 N (6.6 % of the 754 N
    # the cap side develops at 0.6 MPa), Coulomb 35 N, beta 50 N s/m (+36 N at the 0.73 m/s of
    # Fig. 7), limit speed 5 mm/s. None of the Fig. 7 figures moves by more than a few % over
    # 30-80 N breakaway; they are set by the valves and the PI gains.
    friction:
      static_positive_n: 50.0                 # assumed
      static_negative_n: 50.0                 # assumed (symmetric: no map exists)
      limit_speed_positive_m_per_s: 0.005     # assumed: a few mm/s, as measured maps of small cylinders
      limit_speed_negative_m_per_s: 0.005     # assumed
      stick_speed_ratio: 0.05                 # assumed: as LASHIP (Locateli: 5 % of the limit speed)
      curve_positive_coefficients: [35.0, 50.0, 0.0]  # assumed c0 = Coulomb [N], c1 = beta [N s/m] (P1 eq. 3), c2 = 0
      curve_negative_coefficients: [35.0, 50.0, 0.0]  # assumed
    initial:
      position_m: 0.100            # P1 §III-B: "The piston starting position is assumed to be at the center"
      pressure_a_pa: 6.054e+5      # force balance with chamber b at supply: p_a,g = 0.6 MPa * A_b / A_a = 0.504 MPa gauge
      pressure_b_pa: 7.013e+5      # P1: chamber 1 at the supply pressure
    sensors:
      position:
        kind: encoder              # P1 §I: optical reflective encoder on a laser-stripe code strip
        encoder_pitch_m: 1.69e-4   # P1 §I: "0.169mm laser stripe pitch"
      pressure:                    # P1 §II: one pressure sensor on chamber 2, read by the PSoC ADC
        noise_std_pa: 500.0        # assumed: 0.05 % of a 1 MPa gauge sensor after a 10-12 bit ADC (~250-1000 Pa)
        filter_order: 1            # assumed: RC anti-aliasing filter before the PSoC ADC
        filter_cutoff_hz: 50.0     # assumed: well above the pressure dynamics of Fig. 7, below the 1 kHz sampling

/**/valve_driver:
  ros__parameters:
    pwm:
      # assumed: P1 drives the valves by "PSoC PWM duty cycle" with no frequency. 50 Hz: the middle
      # of the 10-60 Hz that PWM valve drives use (Locateli et al. survey it), >= 4 x the few-ms
      # response of miniature solenoid valves, and 5 periods inside Fig. 7's 0.109 s rise time.
      # Much longer periods (>= 33 ms) make this small, light cylinder follow each pulse (a PWM
      # ripple of several mm at rest); 10 ms gives the same Fig. 7 figures within 5 %.
      period_s: 0.020
      min_pulse_width_s: 0.0       # assumed: ideal valves, as P1's model
    command_timeout_s: 0.5         # assumed: de-energise both valves after 25 PWM periods without a duty command

/**/controller:
  ros__parameters:
    sample_period_s: 0.001         # assumed: 1 kHz control interrupt on the PSoC (20 samples per PWM period)
    mode: position
    duty_cycle_law: ipa            # P1 §II valve table: valve 1 on -> chamber 2 fills, valve 2 on -> it exhausts, both off -> hold
    # PI (P1 §V: "Proportional Integral (PI) controller"; d = 0). Gains not published; P1 Table III:
    # the simulation's Kp and Ki are "big", the hardware's "small". These are the HARDWARE (small)
    # gains for the wiring above, assumed: Kp 20 u/m (full valve opening at 50 mm of error), Ki
    # 5 u/(m s). The scenarios of P1's simulation figures set the large ones (Kp 70, Ki 250).
    pid:
      p: 20.0                      # assumed (see above) [u/m]
      i: 5.0                       # assumed [u/(m s)]
      d: 0.0                       # P1: PI
      u_min: -1.0                  # duty-cycle laws take |u| <= 1
      u_max: 1.0
      # The integral clamp bounds the integral TERM I (in u, as the output), not the integral of
      # the error. +-1 (the integral alone at most full output) would be the natural bound, but the
      # scenarios of P1's simulation inherit it, and there (Simulink's PID: no anti-windup, no
      # integrator limit) the windup IS Fig. 7's 35 % overshoot: I reaches 2.4 in ipa_step (5.3
      # with the 0.2 s encoder dropout); +-1 cuts the overshoot to 18 %, +-2 to 31.5 %, +-3 leaves it.
      i_min: -10.0                 # assumed: P1 gives no integral limit; +-10 because it never binds in P1's figures (above) and still bounds the integrator
      i_max: 10.0                  # assumed: as i_min, symmetric because |u| <= 1 is
      antiwindup: conditional_integration  # assumed for the hardware: a PSoC loop would clamp; the simulation scenarios use none (Simulink's PID default)
      derivative_filter_time_constant_s: 0.0  # no derivative term
      derivative_on: measurement
