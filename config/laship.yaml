# LASHIP rig (Locateli, De Negri, De Pieri: "A servo-pneumatic positioning system driven by fast
# switching on/off valves"; referred to as P2 below). ROS 2 parameter file: use it as it is with
#   ros2 run pneumatic_rig plant_simulator --ros-args --params-file config/laship.yaml
# SI units, absolute pressures. Every value names its source, or says `assumed:` and why.
# Letters: valve a = fast-switching valve 1V1 ("valve A"), valve b = 1V2 ("valve B");
# chamber a = chamber A (grows with x), chamber b = chamber B.
# SIGN CONVENTION (docs/YOUR_CYLINDER.md): x = 0 at the end of the stroke where chamber A is
# smallest, x > 0 towards the other end; chamber A grows with x (a symmetric cylinder: A_A = A_B).
/**:
  ros__parameters:
    cylinder:
      stroke_m: 0.160              # P2 Table 2 "actuator length" L; Festo DNG-125-160
      piston_area_a_m2: 1.15e-2    # P2 Table 2 "annular area" A (symmetric cylinder: A_A = A_B)
      piston_area_b_m2: 1.15e-2    # P2 Table 2
      dead_volume_a_m3: 2.832e-5   # P2 Table 2 V_A0
      dead_volume_b_m3: 2.83e-5    # P2 Table 2 V_B0
    # P2 Table 2 gives "supply pressure 7 bar" without saying gauge or absolute. Taken as
    # ABSOLUTE: the chamber pressure transducers (HBM P8AP) are absolute-pressure sensors, and
    # P2 Fig. 9 shows chamber A "already at the supply pressure" just below 7 bar with all
    # pressures between 6.2 and 7.2 bar. With 7 bar gauge (8 bar abs) Fig. 9 would top near 8 bar.
    supply_pressure_pa: 7.0e+5
    ambient_pressure_pa: 101325.0  # assumed: standard atmosphere (the paper does not state it)

/**/plant_simulator:
  ros__parameters:
    integration_step_s: 5.0e-5     # P2: "integration step of 5x10^-5 s" (simulation and dSPACE)
    publish_rate_hz: 1000.0        # assumed: 1 kHz sensor sampling, as the node suite's default
    # assumed: the paper samples no supply (P2 Table 2: a regulated 7 bar); a regulator's output
    # moves over tens of ms, so a supply transducer at 100 Hz (a common industrial output
    # rate) is enough and shows a supply fault within 10 ms.
    supply_rate_hz: 100.0          # assumed (see above); the loop's topics keep publish_rate_hz
    # piston/state (ground truth) at every sample (0): the encoder's quantisation and the
    # force-mode metrics (its effort) are read against it sample by sample.
    state_rate_hz: 0.0
    seed: 1                        # sensor noise seed: the same seed gives the same run
    gas:
      gas_constant_j_per_kg_k: 288.0      # P2 Table 2 R
      heat_capacity_ratio: 1.4            # P2 Table 2 (specific heat ratio)
      polytropic_index: 1.4               # P2 eq. 3: isentropic chambers
      pipe_polytropic_index: 1.0          # P2 eq. 4 as printed: RT/V without k (isothermal reading)
      temperature_k: 293.15               # P2 Table 2 T1, T_A, T_B
      reference_density_kg_per_m3: 1.22   # P2 Table 2 rho0 (ISO 6358 reference)
      reference_temperature_k: 293.15     # P2 Table 2 T0
    load:
      moving_mass_kg: 2.16         # P2 Table 2 "mass of actuator piston" M
      external_force_n: 0.0        # assumed: the test bench of P2 Fig. 5 runs unloaded (F_c = 0)
    pneumatics:
      wiring: three_way_per_chamber  # P2 Fig. 1: one 3/2 valve per chamber (1V1 -> A, 1V2 -> B)
      flow_law: iso6358              # P2 eq. 1-2
      laminar_ratio: 0.999           # assumed: linear segment for p2/p1 > 0.999 (Simscape's default threshold)
    valve_a:                       # Festo MHE3-MS1H-3/2G-QS-6, P2 Table 1 "fast switching valve 1"
      supply_conductance_m3_per_s_pa: 6.90e-9   # P2 Table 1, path 1-2
      supply_critical_ratio: 0.33               # P2 Table 1, path 1-2
      exhaust_conductance_m3_per_s_pa: 6.17e-9  # P2 Table 1, path 2-3
      exhaust_critical_ratio: 0.36              # P2 Table 1, path 2-3
      opening_delay_s: 0.0         # P2 models the valve as ideal ("the transient state ... can be neglected"); set the datasheet's few ms for a real MHE3
      closing_delay_s: 0.0         # as above
      switching_time_s: 0.0        # as above
    valve_b:                       # P2 Table 1 "fast switching valve 2"
      supply_conductance_m3_per_s_pa: 7.03e-9   # P2 Table 1, path 1-2
      supply_critical_ratio: 0.30               # P2 Table 1, path 1-2
      exhaust_conductance_m3_per_s_pa: 6.16e-9  # P2 Table 1, path 2-3
      exhaust_critical_ratio: 0.33              # P2 Table 1, path 2-3
      opening_delay_s: 0.0         # as valve_a
      closing_delay_s: 0.0
      switching_time_s: 0.0
    # Flow-control valves Camozzi RFU 483-1/8 (1V3 on chamber A, 1V4 on chamber B), P2 Table 1.
    # P2 does not say which way they throttle. assumed: METER-OUT, the usual mounting for cylinder
    # speed control: port 1 at the cylinder, so the low-conductance path 1-2 throttles the air
    # leaving the chamber and the check-valve path 2-1 fills it. Evidence: the choked exhaust of
    # the throttled path at ~6.5 bar gives 2.2e-3 kg/s, i.e. 0.024 m/s, a full stroke in ~6.5 s,
    # close to P2's "about five seconds" and to Fig. 3's speeds (up to 0.04 m/s).
    flow_control_a:
      enabled: true
      to_chamber_conductance_m3_per_s_pa: 5.70e-9    # P2 Table 1, flow control valve 1, path 2-1
      to_chamber_critical_ratio: 0.26                # P2 Table 1
      from_chamber_conductance_m3_per_s_pa: 2.80e-9  # P2 Table 1, flow control valve 1, path 1-2
      from_chamber_critical_ratio: 0.56              # P2 Table 1
      pipe_volume_m3: 9.0e-6       # P2 Table 2 V_manA
    flow_control_b:
      enabled: true
      to_chamber_conductance_m3_per_s_pa: 4.91e-9    # P2 Table 1, flow control valve 2, path 2-1
      to_chamber_critical_ratio: 0.23                # P2 Table 1
      from_chamber_conductance_m3_per_s_pa: 2.74e-9  # P2 Table 1, flow control valve 2, path 1-2
      from_chamber_critical_ratio: 0.60              # P2 Table 1
      pipe_volume_m3: 9.0e-6       # P2 Table 2 V_manB
    # Friction (P2 Fig. 2-3). Fig. 3 gives only its axes (+-0.04 m/s, +-400 N) and the shape:
    # static friction F_S at rest, curve A a 2nd-order polynomial above the limit speed. All
    # values below are assumed, CALIBRATED on P2's simulated sine (Fig. 12: tracking error up to
    # 0.4 mm) while keeping the steps of Fig. 7-9 (steady-state error < 0.3 mm, pressures in
    # 6.2-7.2 bar). What the calibration showed (laship_sine_8mm, max error after the first 1 s,
    # mean over noise seeds 1-8; curve A ~300 N at 0.04 m/s, v_lim 3 mm/s):
    #   F_S =   0 N: 0.21 mm (the lag of P = 1000 alone: u ~ 0.2-0.3 to move at 2.5 mm/s)
    #   F_S =  80 N: 0.37 mm    F_S =  90 N: 0.39 mm (worst seed 0.40)    F_S = 100 N: 0.41 mm
    #   F_S = 150 N: 0.48 mm    F_S = 250 N: 0.60 mm (the previous assumed 250/230 N)
    # The error is the ~0.25 mm lag plus the stick at each reversal, where the force must swing
    # from +F_C to -F_S before the piston follows; only F_S moves it (c0, c1, c2 and v_lim change
    # it by < 0.02 mm, less than the noise-seed spread). So 0.4 mm needs F_S <= ~90 N; 85 N keeps
    # every seed below 0.39 mm. 85 N is 1.2 % of the 6.9 kN that A = 1.15e-2 m^2 gives at 6 bar: low
    # for a 125 mm bore (the usual guess is 100-300 N), plausible for a well-run-in cylinder, and
    # the one way to reach P2's 0.4 mm with the meter-out flow-control valves assumed below.
    # Curve A climbs to ~310 N at 0.04 m/s, so Fig. 3's +-400 N axes hold its data (an
    # auto-scaled MATLAB axis of +-400 N means data between 300 and 400 N); it dominates the
    # 10 mm step's speeds, not the sine's (<= 2.5 mm/s). Slightly asymmetric, as measured maps are.
    friction:
      static_positive_n: 85.0                 # assumed, calibrated (see above): F_Sp
      static_negative_n: 80.0                 # assumed, calibrated: F_Sn
      limit_speed_positive_m_per_s: 0.003     # assumed (v_Limp), Fig. 3's lowest-speed points: a few mm/s
      limit_speed_negative_m_per_s: 0.003     # assumed (v_Limn)
      stick_speed_ratio: 0.05                 # P2: stick speeds v_0 are 5 % of the limit speeds
      curve_positive_coefficients: [60.0, 2500.0, 90000.0]   # assumed c0 [N], c1 [N s/m], c2 [N s^2/m^2]: 68 N at v_lim (below F_S: the Stribeck drop), 304 N at 0.04 m/s
      curve_negative_coefficients: [57.0, 2400.0, 95000.0]   # assumed: 65 N at -v_lim, 305 N at -0.04 m/s
    initial:
      position_m: 0.070            # P2 Fig. 6: the step responses start at 0.070 m
      pressure_a_pa: 7.0e+5         # P2 Fig. 9: both chambers start near the supply pressure (u = 0: both valves at 100 %)
      pressure_b_pa: 7.0e+5
    sensors:
      position:
        kind: analog               # Balluff BTL5-A11 analog transducer (P2 Fig. 1, 1S3)
        noise_std_m: 2.0e-5        # assumed: 20 um rms electromagnetic noise ("considerable", P2); the 0.3 mm errors of Fig. 8 bound it
        filter_order: 2            # P2: second-order low-pass
        filter_cutoff_hz: 70.0     # P2: 70 Hz
      pressure:
        noise_std_pa: 200.0        # assumed: HBM P8AP, 0.3 % class on 10 bar; 200 Pa rms after the ADC
        filter_order: 1            # P2: first-order filters
        filter_cutoff_hz: 100.0    # P2: 100 Hz

/**/valve_driver:
  ros__parameters:
    pwm:
      period_s: 0.033              # P2: "A period of 0.033 s for the PWM signal"
      min_pulse_width_s: 0.0       # P2 applies none
    command_timeout_s: 0.5         # assumed: de-energise both valves after 15 PWM periods without a duty command

/**/controller:
  ros__parameters:
    sample_period_s: 0.001         # assumed: 1 kHz (P2's dSPACE ran the PID at the 5e-5 s step; 1 kHz is 33 samples per PWM period)
    mode: position
    duty_cycle_law: laship         # P2 eq. 6: one chamber always pressurised
    pid:
      p: 1000.0                    # P2: P = 1000 (error in m, u dimensionless)
      i: 70.0                      # P2: I = 70
      d: 1.0                       # P2: D = 1
      u_min: -1.0                  # P2 eq. 6 takes |u| <= 1
      u_max: 1.0
      # The integral clamp bounds the integral TERM I (in u, as the output), not the integral of
      # the error: +-1 lets the integral alone command at most full output, whatever pid.i.
      i_min: -1.0                  # assumed: P2 gives no integral limit; +-1 because beyond full output the integral is windup only (the paper scenarios need |I| < 0.08)
      i_max: 1.0                   # assumed: as i_min, symmetric because |u| <= 1 is
      antiwindup: conditional_integration  # assumed: P2 does not say; clamping is Simulink's usual choice
      derivative_filter_time_constant_s: 0.01  # assumed: Simulink PID default filter coefficient N = 100
      derivative_on: measurement   # assumed: no derivative kick on the setpoint steps
