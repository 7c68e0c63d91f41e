# Festo DSNU-25-200-style cylinder (the docs/YOUR_CYLINDER.md example): written by `pneumatic-rig rig new --like laship`.
# ROS 2 parameter file; SI units, absolute pressures (the supply is given as gauge).
# Every value says where it comes from: given (the datasheet), derived: (the rule),
# assumed: (the rule; measure it), or copied from the like-rig config/laship.yaml (its
# source is written there). `pneumatic-rig rig info FILE` prints the figures.
#
# SIGN CONVENTION: chamber a grows with x. x = 0 at the a-side end of the stroke,
# x > 0 towards the b-side end, up to the stroke. Chamber b is the rod side, so x = 0 is the retracted end (the piston at the cap), x > 0 extends the rod.
#
# Derived figures (rig info): A_a = 490.9 mm^2, A_b = 412.3 mm^2, V_a0 = 4.98 cm^3, V_b0 = 4.79 cm^3,
# force at supply 295 N (+x) / 247 N (-x), natural frequency at mid-stroke 13.7 Hz, largest speed 27 mm/s (+x) / 23 mm/s (-x).
/**:
  ros__parameters:
    cylinder:
      bore_m: 0.025                          # given: datasheet bore D
      rod_diameter_m: 0.01                   # given: datasheet rod diameter d
      second_rod_diameter_m: 0.0             # given: a double-rod cylinder's second rod (0: single rod)
      rod_side: b                            # given: chamber b holds the rod
      stroke_m: 0.2                          # given: datasheet stroke L
      end_volume_a_m3: 1.21e-06              # assumed: A_a x 2.46 mm, the like-rig's dead volume per area (config/laship.yaml: V_0 / A); measure it (docs/YOUR_CYLINDER.md)
      end_volume_b_m3: 1.02e-06              # assumed: A_b x 2.46 mm, the like-rig's dead volume per area (config/laship.yaml: V_0 / A); measure it (docs/YOUR_CYLINDER.md)
      tube_a:
        inner_diameter_m: 0.004              # assumed: 6 x 1 mm tube (the valves' QS-6 push-in fittings)
        length_m: 0.3                        # assumed: valve 0.3 m from the port
      tube_b:
        inner_diameter_m: 0.004              # as tube_a
        length_m: 0.3                        # as tube_a
    supply_pressure_pa: 701325.0             # given: 6 bar gauge + ambient
    ambient_pressure_pa: 101325.0            # copied: as config/laship.yaml (assumed: standard atmosphere (the paper does not state it))

/**/plant_simulator:
  ros__parameters:
    integration_step_s: 5e-05                # copied: as config/laship.yaml (P2: "integration step of 5x10^-5 s" (simulation and dSPACE))
    publish_rate_hz: 1000.0                  # copied: as config/laship.yaml (assumed: 1 kHz sensor sampling, as the node suite's default)
    seed: 1                                  # copied: as config/laship.yaml (sensor noise seed: the same seed gives the same run)
    gas:
      gas_constant_j_per_kg_k: 288.0         # copied: as config/laship.yaml (P2 Table 2 R)
      heat_capacity_ratio: 1.4               # copied: as config/laship.yaml (P2 Table 2 (specific heat ratio))
      polytropic_index: 1.4                  # copied: as config/laship.yaml (P2 eq. 3: isentropic chambers)
      pipe_polytropic_index: 1.0             # copied: as config/laship.yaml (P2 eq. 4 as printed: RT/V without k (isothermal reading))
      temperature_k: 293.15                  # copied: as config/laship.yaml (P2 Table 2 T1, T_A, T_B)
      reference_density_kg_per_m3: 1.22      # copied: as config/laship.yaml (P2 Table 2 rho0 (ISO 6358 reference))
      reference_temperature_k: 293.15        # copied: as config/laship.yaml (P2 Table 2 T0)
    load:
      moving_mass_kg: 1.0                    # given: piston, rod and load
      external_force_n: 0.0                  # assumed: unloaded (against +x)
    pneumatics:
      wiring: three_way_per_chamber          # copied: as config/laship.yaml (P2 Fig. 1: one 3/2 valve per chamber (1V1 -> A, 1V2 -> B))
      flow_law: iso6358                      # copied: as config/laship.yaml (P2 eq. 1-2)
      laminar_ratio: 0.999                   # copied: as config/laship.yaml (assumed: linear segment for p2/p1 > 0.999 (Simscape's default threshold))
    valve_a:
      supply_conductance_m3_per_s_pa: 6.9e-09 # copied: as config/laship.yaml (P2 Table 1, path 1-2)
      supply_critical_ratio: 0.33            # copied: as config/laship.yaml (P2 Table 1, path 1-2)
      exhaust_conductance_m3_per_s_pa: 6.17e-09 # copied: as config/laship.yaml (P2 Table 1, path 2-3)
      exhaust_critical_ratio: 0.36           # copied: as config/laship.yaml (P2 Table 1, path 2-3)
      opening_delay_s: 0.0                   # copied: as config/laship.yaml (P2 models the valve as ideal ("the transient state ... can be neglected"); set the datasheet's few ms for a real MHE3)
      closing_delay_s: 0.0                   # copied: as config/laship.yaml (as above)
      switching_time_s: 0.0                  # copied: as config/laship.yaml (as above)
    valve_b:
      supply_conductance_m3_per_s_pa: 7.03e-09 # copied: as config/laship.yaml (P2 Table 1, path 1-2)
      supply_critical_ratio: 0.3             # copied: as config/laship.yaml (P2 Table 1, path 1-2)
      exhaust_conductance_m3_per_s_pa: 6.16e-09 # copied: as config/laship.yaml (P2 Table 1, path 2-3)
      exhaust_critical_ratio: 0.33           # copied: as config/laship.yaml (P2 Table 1, path 2-3)
      opening_delay_s: 0.0                   # copied: as config/laship.yaml (as valve_a)
      closing_delay_s: 0.0                   # copied: as config/laship.yaml
      switching_time_s: 0.0                  # copied: as config/laship.yaml
    flow_control_a:
      enabled: true                          # copied: as config/laship.yaml
      to_chamber_conductance_m3_per_s_pa: 2.24e-10 # derived: config/laship.yaml x 0.0393, the piston area ratio: the needle valve set for the like-rig's piston speed
      to_chamber_critical_ratio: 0.26        # copied: as config/laship.yaml (P2 Table 1)
      from_chamber_conductance_m3_per_s_pa: 1.1e-10 # derived: config/laship.yaml x 0.0393, the piston area ratio: the needle valve set for the like-rig's piston speed
      from_chamber_critical_ratio: 0.56      # copied: as config/laship.yaml (P2 Table 1)
      pipe_volume_m3: 9e-06                  # copied: as config/laship.yaml (P2 Table 2 V_manA)
    flow_control_b:
      enabled: true                          # copied: as config/laship.yaml
      to_chamber_conductance_m3_per_s_pa: 1.93e-10 # derived: config/laship.yaml x 0.0393, the piston area ratio: the needle valve set for the like-rig's piston speed
      to_chamber_critical_ratio: 0.23        # copied: as config/laship.yaml (P2 Table 1)
      from_chamber_conductance_m3_per_s_pa: 1.08e-10 # derived: config/laship.yaml x 0.0393, the piston area ratio: the needle valve set for the like-rig's piston speed
      from_chamber_critical_ratio: 0.6       # copied: as config/laship.yaml (P2 Table 1)
      pipe_volume_m3: 9e-06                  # copied: as config/laship.yaml (P2 Table 2 V_manB)
    friction:
      static_positive_n: 18.9                # assumed: config/laship.yaml x 0.223, the seal perimeter ratio (D + d) / (D_like + d_like) = 35 / 157 mm
      static_negative_n: 17.8                # assumed: config/laship.yaml x 0.223, the seal perimeter ratio (D + d) / (D_like + d_like) = 35 / 157 mm
      limit_speed_positive_m_per_s: 0.003    # assumed: as config/laship.yaml (a few mm/s)
      limit_speed_negative_m_per_s: 0.003    # as above
      stick_speed_ratio: 0.05                # as config/laship.yaml
      curve_positive_coefficients: [13.4, 557.0, 20100.0] # assumed: config/laship.yaml x 0.223, the seal perimeter ratio (D + d) / (D_like + d_like) = 35 / 157 mm
      curve_negative_coefficients: [12.7, 535.0, 21200.0] # as above
    initial:
      position_m: 0.1                        # assumed: mid-stroke
      equilibrium: true                      # the plant computes chamber pressures of zero net force here, the mean pressures of the valves at u_rest (pid.initial_integral): at rest at t = 0
    sensors:
      position:
        kind: analog                         # copied: as config/laship.yaml (Balluff BTL5-A11 analog transducer (P2 Fig. 1, 1S3))
        noise_std_m: 2e-05                   # copied: as config/laship.yaml (assumed: 20 um rms electromagnetic noise ("considerable", P2); the 0.3 mm errors of Fig. 8 bound it)
        filter_order: 2                      # copied: as config/laship.yaml (P2: second-order low-pass)
        filter_cutoff_hz: 70.0               # copied: as config/laship.yaml (P2: 70 Hz)
      pressure:
        noise_std_pa: 200.0                  # copied: as config/laship.yaml (assumed: HBM P8AP, 0.3 % class on 10 bar; 200 Pa rms after the ADC)
        filter_order: 1                      # copied: as config/laship.yaml (P2: first-order filters)
        filter_cutoff_hz: 100.0              # copied: as config/laship.yaml (P2: 100 Hz)

/**/valve_driver:
  ros__parameters:
    pwm:
      period_s: 0.009                        # derived: min(like-rig 33 ms, 1 / (8 f_n) = 9.1 ms) rounded down to 1 ms, >= 5 ms
      min_pulse_width_s: 0.0                 # copied: as config/laship.yaml (P2 applies none)
    command_timeout_s: 0.5                   # copied: as config/laship.yaml (assumed: de-energise both valves after 15 PWM periods without a duty command)

/**/controller:
  ros__parameters:
    sample_period_s: 0.001                   # copied: as config/laship.yaml (assumed: 1 kHz (P2's dSPACE ran the PID at the 5e-5 s step; 1 kHz is 33 samples per PWM period))
    mode: position                           # copied: as config/laship.yaml
    duty_cycle_law: laship                   # copied: as config/laship.yaml (P2 eq. 6: one chamber always pressurised)
    pid:
      p: 466.0                               # derived: K_v / v_max, K_v = omega_n / 8 = 10.8 1/s (below Merritt's 2 zeta omega_n), v_max = 23.1 mm/s; the piston stops within F_S / (F P) = 0.16 mm
      i: 0.0                                 # derived: 0, a PD loop: an integral with static friction hunts (docs/YOUR_CYLINDER.md); pid.initial_integral holds the load
      d: 43.3                                # derived: P / K_v = 1 / v_max (T_d = 1 / K_v = 93 ms): u = (K_v e - v) / v_max
      u_min: -1.0                            # copied: as config/laship.yaml (P2 eq. 6 takes |u| <= 1)
      u_max: 1.0                             # copied: as config/laship.yaml
      i_min: -1.0                            # copied: as config/laship.yaml (assumed: P2 gives no integral limit; +-1 because beyond full output the integral is windup only (the paper scenarios need |I| < 0.08))
      i_max: 1.0                             # copied: as config/laship.yaml (assumed: as i_min, symmetric because |u| <= 1 is)
      antiwindup: conditional_integration    # copied: as config/laship.yaml (assumed: P2 does not say; clamping is Simulink's usual choice)
      derivative_filter_time_constant_s: 0.01 # copied: as config/laship.yaml (assumed: Simulink PID default filter coefficient N = 100)
      derivative_on: measurement             # copied: as config/laship.yaml (assumed: no derivative kick on the setpoint steps)
      initial_integral: -0.45                # derived: u_rest, the command whose duty cycles hold the piston at initial.position_m (zero mean net force over a PWM period, valves in periodic steady state, root found on the plant model): a start at rest (laship law, 9 ms PWM: u_rest = -0.4497; configuration/datasheet.resting_command)
