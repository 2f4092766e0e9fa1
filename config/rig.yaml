# The thesis rig as built: a three-axis pyramidal (linear-delta, 3-PUU) manipulator on three Festo
# DGC-25-500 rodless cylinders, MPYE-5-M5 proportional valves, SDE1 pressure sensors and 1 um linear
# encoders, read and driven through PCI-1720U, PCI-1710UL and PCI-6601 cards at 1 kHz.
#
# Units are in the key names. Every key is required; an unknown key is an error (pneu/config.py).
# Values marked ESTIMATE are not in the thesis and must be identified on the rig (shared/physics/PLANT.md 6).

rig:
  name: afpcl-3puu

geometry:                       # Table 4.1
  base_radius_mm: 734.0         # R: O -> A_i
  platform_radius_mm: 61.0      # r: P -> B_i
  rod_length_mm: 746.0          # l: C_i -> B_i
  guide_angle_deg: 38.0         # alpha, from the horizontal base to the guide axis (Fig. 4.2)
  platform_offset_deg: 15.68    # psi: platform joints at gamma_i + psi
  azimuths_deg: [0.0, 120.0, 240.0]   # gamma_i of limbs A, B, C
  min_rod_guide_cos: 0.10       # |s_i.d0_i|/l below this is near-singular (rod ~ perpendicular to its guide)
  min_rod_frame_det: 0.05       # |det[s_1 s_2 s_3]|/l^3 below this is near-singular (rods ~ coplanar, J loses rank)

cylinders:                      # Table 2.1, Table 5.1
  bore_mm: 25.0
  stroke_mm: 500.0
  stroke_origin_mm: -250.0      # d_i at piston position y_i = 0 (the upper end); y in [0, 500] <-> d in [-250, 250]
  dead_volume_a_cm3: 5.0        # upper chamber (P1) inactive volume incl. port; PLANT.md 1.4
  dead_volume_b_cm3: 5.0        # lower chamber (P2)

pneumatics:                     # Table 5.1
  supply_bar_abs: 7.013
  ambient_bar_abs: 1.013
  air_temperature_k: 293.0
  heat_ratio: 1.4
  gas_constant_j_per_kg_k: 287.0

valves:                         # MPYE-5-M5-010-B
  min_v: 0.0
  max_v: 10.0
  centre_v: 5.0                 # closed centre; also the safe state
  sonic_conductance_m3_per_s_pa: 3.9e-9   # C at full opening, PLANT.md 1.3
  critical_pressure_ratio: 0.3  # b
  bandwidth_hz: 100.0
  line_delay_min_s: 0.0         # valve-to-chamber tube delay L / c (2.9 ms per m, PLANT.md 1.3), known within
  line_delay_max_s: 0.005       # these bounds. ESTIMATE: the mounting is unknown, so PLANT.md / issue 15's 0-5 ms;
                                # identification measures it (pneu.identified, docs/control.md 2.3)
  positive_v_fills_chamber: a   # u > 5 V connects supply to chamber A (P1, upper)

sensors:
  pressure_full_scale_bar: 10.0 # SDE1-D10: 0-10 bar gauge ...
  pressure_full_scale_v: 10.0   # ... on 0-10 V
  encoder_resolution_um: 1.0    # Jena LIA20
  pressure_lag_s: 0.001         # pressure-sensor first-order lag (3 ms rise, PLANT.md 5)
  encoder_counts_increase_downward: true   # counts grow as the piston moves toward the lower end (y up)

daq:                            # channel map (Table 2.1, Fig. 2.5)
  ao_card: pci1720
  valve_channels: [0, 1, 2]     # PCI-1720U AO0-2 -> valves A/B/C
  ai_card: pci1710ul
  pressure_channels: [[0, 1], [2, 3], [4, 5]]   # PCI-1710UL AI pairs -> (P1, P2) of A/B/C
  extruder_do_bit: 0            # PCI-1710UL DO0 switches the extruder
  counter_card: pci6601
  encoder_counters: [0, 1, 2]   # PCI-6601 counters -> encoders A/B/C
  pci1720_address: auto         # "auto" = discover by IDs in sysfs, or a PCI address like 0000:05:01.0
  pci1710_address: auto
  pci6601_address: auto

masses:
  moving_mass_kg: 0.732         # slider + piston per axis, Table 5.1
  platform_mass_kg: 1.0         # ESTIMATE (PLANT.md 3.2)
  rod_pair_mass_kg: 0.15        # ESTIMATE, two carbon-fibre rods per limb
  gravity_m_per_s2: 9.81

bed:
  z_mm: -300.0                  # first layer height (thesis layers start at z = -300 mm)
  centre_x_mm: 0.0
  centre_y_mm: 0.0

control:                        # docs/control.md; gains of both schemes ("thesis" and "best")
  period_s: 0.001               # 1 kHz (thesis 2.2.1)
  inner_kp_v_per_bar: 6.0       # Eq. 5.2, K_p,in: valve volts per bar of pressure-difference error
  inner_ki_v_per_bar_s: 60.0    # Eq. 5.2, K_i,in
  inner_kb_per_s: 50.0          # Eq. 5.2, K_b,in: back-calculation gain (Fig. 5.2)
  outer_kp_per_s2: 10000.0      # Eq. 5.6, K_P (both schemes)
  outer_kd_per_s: 110.0         # Eq. 5.6, K_D (both schemes)
  outer_ki_per_s3: 10000.0      # best scheme: integral of the joint error added to u_q (0 = off)
  outer_integral_limit_mm_s2: 10000.0  # clamp of that integral's contribution to u_q
  derivative_filter_hz: 60.0    # thesis scheme: first-order filter on the raw position difference
  best_derivative_filter_hz: 350.0  # best scheme: the same filter, and the one on dDeltaP_ref/dt
  pressure_loop_hz: 20.0        # best scheme: the most bandwidth the pressure-difference loop gets (model-inverted valve)
  pressure_loop_margin_deg: 60.0  # ... less if its delay needs it: phase margin 90 - 360 f T_p (docs/control.md 2.3)
  pressure_loop_ki_per_s2: 0.0  # best scheme: integral gain of that loop, (bar/s) per (bar s)
  valve_dead_band: 0.02         # best scheme: nominal spool overlap skipped by the command (fraction of half range)
  friction_coulomb_n: 8.0       # best scheme: nominal friction (PLANT.md 2.1-2.2 mid-range, NOT identified):
  friction_coulomb_per_bar_n: 2.0   #   Coulomb level F_C = F_C0 + k (P1 + P2 gauge, bar)
  friction_breakaway_ratio: 1.2     #   F_S / F_C in the feed-forward (measured best; the plant's nominal is 1.45)
  friction_stribeck_speed_mm_s: 15.0
  friction_viscous_n_s_per_m: 60.0
  friction_lead_s: 0.013        #   friction direction from q_d'(t + lead), 2nd-order Taylor (the pressure difference needs ~this long to swing)
  friction_adapt_gain_per_mm_s: 4.0  # best scheme: adaptation rate of the Coulomb scale (1/(mm s))
  friction_adapt_lambda_per_s: 20.0  # sliding variable s = e + e'/lambda used by that adaptation
  hold_s: 0.5                   # stand still this long at the end of every job trajectory
  settle_window_s: 0.0          # reports exclude this long after the approach (0: nothing excluded)
  prime_loops: 2                # warm-up before every job (trajectory.prime): circles, extruder off (0 = none)
  prime_radius_mm: 10.0         #   circle radius (halved until it fits the workspace and soft limits)
  prime_speed_mm_s: 60.0        #   path speed of the warm-up
  prime_lift_mm: 2.0            #   done this far above the job's first point (clear of the bed / print)

limits:
  soft_min_y_mm: 5.0            # soft limits on every piston, inside the 0-500 mm stroke
  soft_max_y_mm: 495.0
  max_speed_mm_s: 150.0         # task space
  max_accel_mm_s2: 2000.0
  max_jerk_mm_s3: 200000.0
  max_joint_speed_mm_s: 250.0
  max_joint_accel_mm_s2: 4000.0
  corner_tolerance_mm: 0.05
  print_speed_mm_s: 100.0
  travel_speed_mm_s: 150.0
  following_error_min_mm: auto  # FERROR at standstill: auto = the most a fault-free held piston lags (derivations "Following error"), or mm
  following_error_per_mm_s: 0.05 # added per mm/s of reference speed: a reference leaving a held piston lags 1/2 v T_swing, T_swing <= 97 ms (derivations "Following error")
  max_job_points: 2000000

daemon:                         # pneud (docs/protocol.md); "auto" paths follow $XDG_RUNTIME_DIR etc.
  command_endpoint: auto        # auto = ipc://<runtime_dir>/cmd.sock (local only)
  telemetry_endpoint: auto      # auto = ipc://<runtime_dir>/telemetry.sock
  runtime_dir: auto             # auto = $XDG_RUNTIME_DIR/pneu, else /run/pneu (root), else /tmp/pneu-<uid>
  state_dir: auto               # journal + stored jobs + telemetry; auto = $STATE_DIRECTORY, /var/lib/pneu (root) or ~/.local/state/pneu
  keys_dir: none                # CURVE keys directory (pneuctl keys init); none = local access only
  max_message_bytes: 134217728  # zmq MAXMSGSIZE on the command socket (128 MiB: a 2M-point job)
  status_rate_hz: 25.0          # status publications on the telemetry socket
  telemetry_ring_s: 60.0        # shared-memory sample ring between the loop and the writer
  rt_fifo: true                 # raise the loop process to SCHED_FIFO (false: pneud --best-effort, a sim)
  rt_priority: 80               # SCHED_FIFO priority of the loop process
  rt_cpu: 1                     # pin the loop to this CPU, keep the API process off it (-1 = no pinning);
                                # measured here: compute p50 61 -> 44 us, status p99 5.4 -> 2.1 ms (bench_daemon)
  spin_s: 0.0003                # wake this long before each deadline and spin to it (0 = sleep only): the
                                # wake-up latency of a sleep (timer, scheduler, VM) is what makes ticks late
  late_threshold_s: 0.0005      # a tick waking later than this counts as late
  watchdog_late_ticks: 50       # this many late ticks in a row -> FAULT
  watchdog_max_gap_s: 0.100     # one tick-to-tick gap longer than this -> FAULT (stalled loop). 100 ms: the shared VM
                                # this was developed on deschedules even SCHED_FIFO for 40-120 ms. On the real cards
                                # the loop holds it to the drift bound (16.3 ms with these defaults, docs/security-
                                # derivations.md "Watchdog"); ~0.005 on a real RT host is inside it

homing:                         # pneu.rt.homing: seek the end stops, then park above the bed
  speed_mm_s: 40.0              # slider speed while seeking the end stops
  max_valve_offset_v: 1.5       # valve authority while homing (gentle push on the stop)
  kp_v_per_mm: 0.5              # relative position loop gain while homing
  lead_mm: 3.0                  # the homing reference never runs further than this ahead of the piston
  stall_window_s: 0.3           # no more than stall_mm of motion in this window = stalled
  stall_mm: 0.1
  stroke_tolerance_mm: 3.0      # upper-stop vs lower-stop measurements must agree with the stroke
  park_height_mm: 50.0          # park pose above the bed centre after homing

motion:                         # the loop's own moves and its path-rate ramps
  move_speed_mm_s: 60.0         # peak piston speed of internal moves (park, to job start)
  pause_ramp_s: 0.4             # time to ramp the path speed to 0 (pause/abort) or back (resume)

safety:                         # per-tick checks. pneu.rt.safety in every state: the physical windows;
                                # pneu.rt.plausibility on a job's path. Each threshold's derivation in rig
                                # quantities: docs/security-derivations.md, section named in the comment;
                                # summary docs/security.md "Fault checks from physics"
  encoder_jump_mm: 2.0          # a step per tick above the 1.1-1.9 m/s full-open speed (derivations "Encoder jump")
  pressure_min_bar: -0.5        # gauge window (derivations "Out of range"): no chamber reads above 6.44 bar
  pressure_max_bar: 7.5         # (6.15 + offset, gain, noise); the minimum is vacuous on the 0-10 V ADC
  pressure_open_bar: 0.05       # a reading at/below this = open circuit, 0 V (derivations "Open circuit": an
                                # operating-point bound, the controller keeps chambers > 0.24 bar gauge)
  pressure_stuck_ticks: 10      # identical codes on this many ticks with the pneumatics changing -> stuck sensor
                                # (raised to the chance run of pressure_noise_min_bar: 16 at 0.005 bar;
                                # derivations "Stuck pressure sensor")
  pressure_stuck_short_ticks: 3 # ... or on this many while the chamber-model envelope excludes "no change" by
  pressure_stuck_gap_bar: 0.02  # ... more than this (8 ADC steps; needs the envelope to bound the flow map)
  pressure_stuck_sibling_ticks: 4  # ... or on this many while the other chamber, same spool and piston, moved
  pressure_stuck_sibling_bar: 0.07 # ... more than this (its run also raised to the chance run)
  # rig quantities the bounds below are built from (docs/security.md, "Fault checks from physics"), replaced
  # by identified.yaml's values when the rig was identified (pneu.identified.apply)
  pressure_noise_bar: 0.0225    # sigma_p, white noise per reading: the largest an unidentified sensor may have
                                # (0.05-0.1 % FS class, PLANT.md 5, x3: the SDE1's own noise is not in a datasheet)
  pressure_noise_min_bar: 0.005 # the quietest a sensor of that class may be (0.05 % FS): sets how long a run of
                                # one repeated code a live sensor shows by chance (derivations "Stuck pressure sensor")
  pressure_offset_bar: 0.15     # e_off, per-sensor offset: 1.5 % FS of 10 bar (PLANT.md 5)
  pressure_gain_error: 0.005    # e_gain, per-sensor gain error (PLANT.md 5)
  noise_k: 7.0                  # k: sigmas of a noise bound (one-sided 1e-12 per test: 1e-11 per tick over the chambers)
  valve_null_band: 0.07         # dead band 0-5 % + null offset +-2 % of half range (PLANT.md 1.3, 5)
  valve_flow_gain_lo: 0.6       # least flow of an open edge / the config's C: C -20 % (PLANT.md 1.3) x per-edge area 0.8
  # frozen encoder (docs/security.md, "Frozen encoder"): no count change while the force exceeds what static
  # friction can hold, or while the chamber pressures leave what a stuck piston's valve flows allow
  frozen_breakaway_n: [80.0, 80.0, 80.0]  # F_S,max per axis (N): Coulomb up to 40 N x breakaway up to 2 (PLANT.md 2.2, issue 15)
  frozen_gravity_n: 18.0        # |G_i| bound: gravity along a guide 9-15 N + 20 % (PLANT.md 3.2)
  frozen_coupling_n: 5.2        # rod forces from the other axes' accelerations: 1.3 kg off-diagonal M x 4 m/s^2
  frozen_window_ticks: 4        # force averaged over this many ticks: 1 + ceil((t_1 one count from rest + 1 ms lag) / dt)
  # chamber model envelope (derivations "Valve stuck open", "Supply lost"): its thresholds follow from the noise,
  # pneu.rt.plausibility.noise_thresholds_bar: valve 4.73 sqrt(2) sigma_p, supply per chamber k sqrt(2) sigma_p,
  # supply common mode 2 k sigma_p (0.151 / 0.223 / 0.315 bar at sigma_p 0.0225, k 7)
  model_window_ticks: 8         # the residual's window (8: a lost supply 0-6 ticks after its onset, 4: 0-10)
                                # the commands it looks back over follow from the loop delay (ZOH, tick, the
                                # longest line valves.line_delay_max_s, spool settling, sensor lag): 17 ticks
  supply_model_ticks: 2        # a chamber short of its envelope (sibling inside) on this many ticks in a row -> supply lost
  supply_common_ticks: 1        # chambers short on two or more axes at once, summed over 2 k sigma_p, on this many
                                # ticks in a row -> supply lost (the common-mode rule)
  supply_fall_bar: 0.4          # mean chamber pressure this far below its value at the path's start -> supply lost
  supply_drop_bar: 0.08         # ... or falling this much (6-19 sigma of the mean's noise; an operating-point
                                # bound: derivations "Supply lost") ...
  supply_drop_ticks: 5          # ... within this many ticks
  valve_check_ticks: 5          # backstop behind the envelope: a command saturated one way (|u - centre| above
  valve_saturated_v: 4.5        # valve_saturated_v) past the line, spool and sensor settling and then at least
                                # valve_check_ticks, the piston not moving that way, and the pressure difference
                                # along the push fell since by > 2 k sigma_p + supply droop -> valve stuck
                                # (docs/security-derivations.md, "Valve stuck": an open spool cannot make it fall)
