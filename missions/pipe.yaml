# A mesh tunnel (issue 15, part 4): the tunnel mission's swarm and tuning through an 80 m pipe of
# 12 m radius with three bumps on its wall, read from a mesh file as a scan would be.
# Make the mesh first: python3 tools/make_mesh_tunnel.py  (writes missions/scans/pipe.stl)
# Everything but name, tunnel, obstacles and vehicles is missions/tunnel.yaml's, with its sources.
name: pipe
seed: 42                      # Source: §3.3, the article's figures use random seed 42

origin:                       # the article has no geodetic anchor:
  lat_deg: 47.397742          # Reason: PX4 SITL's default home (Zurich), so the emulator and
  lon_deg: 8.545594           # Reason:   real SITL agree by default (as lat_deg)
  alt_m: 488.0                # Reason:   as lat_deg (AMSL)
  x_bearing_deg: 0.0          # Reason: mission x points north; any bearing works.

control:
  rate_hz: 50.0               # Source: issue 2 (50 Hz control)
  time_limit_s: 240.0         # Reason: 2.5x the ~95 s nominal mission; ends runs that stall.
  goal_tolerance_m: 1.0       # Source: issue 2 (within 1 m of P_e / of the slot)
  goal_hold_s: 2.0            # Source: issue 2 (held for 2 s)

tunnel:
  mesh: scans/pipe.stl        # Reason: issue 15; centreline and radius fitted from the mesh (the
                              #   analytic keys do not apply); relative to this file

obstacles:
  radius_m: 1.0               # Source: §3.1.2, r_o
  bands:                      # Reason: the article's groups, thinned for a bore of 9-12 m radius
    - {count: 1, from_m: 15.0, to_m: 25.0}   #   (the tunnel's is 15-20 m): entrance region
    - {count: 2, from_m: 40.0, to_m: 55.0}   #   the bumped middle
    - {count: 1, from_m: 65.0, to_m: 72.0}   #   exit approach
  radial_fraction_max: 0.6    # Reason: as the tunnel mission's: centres within 0.6 R of the centreline
                              #   (here 5.4-7.2 m), the band the cross (4.8 m arms here) sweeps.
  min_spacing_m: 4.0          # Reason: centre-to-centre; leaves >= 2 m between surfaces, so a
                              #   1 m vehicle always has a gap (the article: "slalom" layouts).
  density_sigma_m: 5.0        # Source: §3.1.2, sigma

limits:
  v_max_mps: 12.0             # Source: Table 1
  a_max_mps2: 10.0            # Source: Table 1
  uav_radius_m: 0.5           # Source: §3.1.2, r_uav
  safety_margin_m: 0.2        # Source: §3.1.2, delta (d_safe = 1 + 0.5 + 0.2 = 1.7 m)
  tilt_max_deg: 0.0           # Reason: issue 11; 0 = the autopilot's default maximum tilt (PX4
                              #   MPC_TILTMAX_AIR 45 deg, ArduPilot ANGLE_MAX 30 deg).
  tilt_fraction: 0.9          # Reason: commands are capped at 0.9 g tan(tilt) (8.8 m/s^2 PX4, 5.1 m/s^2
                              #   ArduPilot): at 5.66 m/s^2 ArduPilot's 5 m/s^3 jerk limit still rang
                              #   into a limit cycle (training seed 83 never reached the goal); at 10
                              #   seeds 14, 83, 94 timed out and 85 touched the wall (docs/decisions.md).

# Source: §3.1.4, cross of five: UAV 3 leads in the centre, 1 up, 4 down, 2 right, 5 left.
# slot = standard offset from the leader in spacings (forward, left, up), rotated by the
# leader's heading. home_m: takeoff point on the ground. staging_m: airborne, 12 m before the
# entrance plane on its axis, line abreast 5 m apart: outside the tunnel, not yet in formation.
# Reason (homes, staging): the article starts in formation at the entrance; the issue asks
# for a take-off and form-up first. Each vehicle boots at its own home (own LOCAL_NED origin).
vehicles:                     # Reason: the tunnel mission's cross, staged 3 m before the entrance on
                              #   its axis (sigma 0.6 at its 12 m radius), so the swarm enters through
                              #   the portal; homes in a line across the axis, so landing points
                              #   (their pattern carried past the exit) lie outside the tunnel
  - {id: 1, slot: [0.0, 0.0, 1.0],  home_m: [6.33, 1.12, 0.0],   staging_m: [7.21, -1.11, 24.79]}
  - {id: 2, slot: [0.0, -1.0, 0.0], home_m: [8.98, -5.56, 0.0],  staging_m: [8.98, -5.56, 20.0]}
  - {id: 3, slot: [0.0, 0.0, 0.0],  home_m: [7.21, -1.11, 0.0],  staging_m: [7.21, -1.11, 20.0]}
  - {id: 4, slot: [0.0, 0.0, -1.0], home_m: [8.1, -3.33, 0.0],   staging_m: [7.21, -1.11, 15.21]}
  - {id: 5, slot: [0.0, 1.0, 0.0],  home_m: [5.44, 3.34, 0.0],   staging_m: [5.44, 3.34, 20.0]}

formation:
  leader_id: 3                # Source: §3.1.4
  spacing_m: 8.0              # Source: Table 1, §3.1.4 d_spacing
  sigma_base: 1.0             # Reason: full-size formation where the tunnel has its base radius.
  ref_radius_m: 20.0          # Reason: r_ref = R_b, so sigma = R(t)/R_b: the cross shrinks with the
                              #   tunnel (to 6 m arms at r_min = 15 m) and keeps its wall clearance.
  beta_v: 0.0                 # Reason: at the 1.5 m/s cruise, gamma_v would shrink the cross by
                              #   beta_v/3; speed-scaling a cross that lies in the cross-section buys
                              #   nothing, so it is off (configurable).
  stretch_speed_mps: 5.0      # Source: §3.1.4, v_thresh
  stretch_spm: 0.02           # Source: §3.1.4, kappa
  stretch_max: 0.2            # Source: §3.1.4, "up to 20 %"
  recovery_distance_m: 35.0   # Source: §3.1.4, d_recovery
  slowdown_alpha: 1.2         # Source: §3.1.4, alpha_slowdown
  slowdown_min: 0.5           # Source: §3.1.4, eta = max(0.5, ...)
  formup_tolerance_m: 1.5     # Reason: the traverse starts once every follower is within 1.5 m
                              #   of its slot (below the 2.5 m p90 target, above hover noise).
  formup_timeout_s: 30.0      # Reason: a follower that cannot form up in 30 s will not; go anyway
                              #   and let the leader slowdown hold the formation together.
  assign: hungarian           # Reason: issue 12; the vehicles take the listed slots by the least summed
                              #   squared staging-to-slot distance (the leader keeps its own), so
                              #   straight form-up paths do not cross; `as_listed`: each flies its `slot`.
                              #   Here it changes nothing: the staging already matches the cross.
  fit: true                   # Reason: issue 12; slots shrink and spread to fit the bore (swarmgcs/core/fit.py);
                              #   false keeps the article's sigma alone.
  min_separation_m: 2.4       # Reason: issue 12; 2 (r_uav + delta) = 1.4 m, contact with both margins,
                              #   plus 1 m for two vehicles' tracking errors (p90 0.8 m on seed 42):
                              #   slots closer than this in the cross-section spread along the axis.
  fit_clearance_m: 1.7        # Reason: issue 12; slots stay within R - r_uav - delta - 1.7 m of the axis:
                              #   the outermost centre 2.4 m from the wall, where the wall's avoidance
                              #   weight is 0.5 (lambda_wall_m2 4); closer, avoidance outweighs tracking.
  fit_lookahead_m: 10.0       # Reason: = avoidance.lookahead_m (~7 s at cruise): the formation fits the
                              #   bore 10 m before its front gets there.
  fit_taper: 0.5              # Reason: slots move at most 0.5 m per metre the leader flies (0.75 m/s at
                              #   cruise, half the fly-to speed): a 9-vehicle column (19 m tail) forms
                              #   within ~40 m. Here R/r_ref already keeps the cross inside (sigma_fit >= 0.92);
                              #   only the recovery's standard cross is held to 0.92 where the bumps narrow it.

leader:
  cruise_speed_mps: 1.5       # Reason: the article's time axes span ~100 s for ~92 m of tunnel.
  accel_mps2: 0.5             # Reason: the reference ramps to cruise in 3 s, far inside a_max.

# Staging and the finish track a reference that moves on the straight leg to the target with a
# trapezoidal speed profile (issue 11, item 5), not a step of the target; all arrive together.
fly_to:
  speed_mps: 1.5              # Reason: leader.cruise_speed_mps: no faster than through the tunnel.
  accel_mps2: 0.5             # Reason: leader.accel_mps2: 3 s to cruise, far inside a_max and jerk.

trigger:
  delta_base_m: 0.5           # Source: Table 1
  delta_max_m: 3.0            # Source: Table 1
  delta_min_m: 0.15           # Source: Table 1
  alpha_inc: 0.04             # Source: Table 1
  alpha_dec: 0.25             # Source: Table 1
  cooldown_s: 0.6             # Source: Table 1, T_cool
  window: 10                  # Source: Table 1, W
  beta_per_m: 1.0             # Reason: exp(-beta |e|) halves the decrease rate at 0.7 m error:
                              #   the threshold tightens fastest once the error is already small.
  c_g: 1.0                    # Reason: the progress blend xi reaches 1 at T_total (the mission end).
  c_t: 0.5                    # Reason: final threshold delta_base (1 - c_t) = 0.25 m near the goal,
                              #   well inside the 1 m goal tolerance.

impulse:
  k_base: 6.5                 # Source: Table 1
  c_e_per_m: 0.5              # Reason: gamma = clip(0.5 |e|, 0.5, 1): full gain from 2 m error.
  c_o: 1.0                    # Reason: mu = 1/(1 + c_o e^(-d/d_ref)) halves the impulse at contact
                              #   and is 0.95 at 3 d_ref.
  d_ref_m: 3.0                # Reason: the 3 m perception blind zone: obstacles closer than that soften it.

gains:
  k_p: 3.0                    # Reason: issue 11; Table 1 gives 2.0. With the identified plants'
                              #   0.1-0.2 s of delay and lag, Table 1's k_p = 2, k_d = 1.5 (zeta 0.53)
                              #   rings: seed 42 on PX4 SIH p50 0.49 m (0.26 m with 3, 3); training
                              #   seeds 0-11, (2, 2.5) -> (3, 3): p90 median 0.81 -> 0.60 m on PX4 SIH,
                              #   0.75 -> 0.57 m on ArduPilot (docs/decisions.md).
  k_d: 3.0                    # Reason: as k_p (Table 1's k_v is 1.5): zeta = k_d / (2 sqrt(k_p)) 0.87.
  k_i: 0.15                   # Source: Table 1
  k_f: 0.6                    # Source: Table 1
  k_c: 0.0                    # Reason: consensus is off until the bus issue supplies neighbour
                              #   states; the leader-follower law already closes the formation.
  i_max_ms: 2.0               # Reason: k_i I_max = 0.3 m/s^2, a bias trim that cannot saturate.
  c_v_s2pm2: 0.5              # Reason: lambda = 1/(1 + 0.5 v^2) halves the integral at 1.4 m/s.
  e_max_m: 1.5                # Reason: issue 11; a far target (form-up, fly-to) is approached at
                              #   k_p e_max / k_d = 1.5 m/s, not with a command that grows with the
                              #   distance: on the ArduPilot plant (5 m/s^3 jerk limit, 30 deg tilt) the
                              #   unclipped law rang into a +-12 m limit cycle at form-up (seed 42).
  damping: velocity_error     # Reason: the spec's Choice, k_d (v_d - v); `absolute` is the article's
                              #   printed k_d (-v), which lags a moving leader (docs/decisions.md).

terminal:
  d_term_m: 0.3               # Reason: below delta_base: terminal control takes over only once
                              #   the trigger has nothing left to do.
  k_t0: 2.0                   # Reason: = k_p, so the law is continuous with the between-trigger one.
  k_t1: 0.1                   # Reason: +2 1/s^2 stiffness at the target (k_t1/epsilon), bounded.
  k_b0: 1.5                   # Reason: Table 1's k_d; terminal control acts within 0.3 m only.
  k_b1: 0.5                   # Reason: extra damping near the target against overshoot.
  sigma_m: 0.3                # Reason: the damping boost acts within ~d_term.
  c_d_per_s: 2.0              # Reason: relative speed capped at 2 |e| m/s: arrives in ~0.5 s, no overshoot.
  epsilon_m: 0.05             # Reason: bounds k_t1/(|e| + eps); 5 cm is below position noise.

consensus:
  w1: 1.0                     # Reason: equal weight to offset error (used once k_c > 0).
  w2: 0.5                     # Reason: velocity agreement at half weight.

transmission:
  policy: event               # Source: the article's method; `--policy periodic` sends every tick
  command_tolerance_mps2: 0.6 # Reason: tuned on training seeds (docs/decisions.md): resend when the
                              #   command drifts 0.6 m/s^2 from what the vehicle holds.
  deficit_tolerance_mps: 0.015 # Reason: resend once holding the old setpoint has cost 1.5 cm/s of
                              #   velocity (integral of command - held); 0.01 before issue 11. With the
                              #   identified plants and the observer, fly at speedup 4 sent up to
                              #   10.06 Hz (PX4) at 0.01; 0.015 gives 7.4-8.0 Hz, seed-42 sim p50 the
                              #   same (0.236 m) at 8.00 -> 7.12 Hz (docs/decisions.md).
  lead_s: 0.12                # Reason: send the command 120 ms ahead along its trend (the order of
                              #   half a hold: 0.09 s at the 5.4 Hz median rate); training seeds 0-47
                              #   chose it over 0.03-0.1; both policies use it (docs/decisions.md,
                              #   "Command lead").
  lead_filter_s: 0.1          # Reason: smooth that trend over 0.1 s: unsmoothed (lead 0.08 s), live
                              #   telemetry's timing jitter raised PX4's fly rate 7.8 -> 9.0 Hz; 7.5
                              #   smoothed.
  keepalive_s: 0.4            # Reason: PX4 leaves offboard below 2 Hz; 0.4 s keeps a 20 % margin.

communication:
  range_m: 20.0               # Source: Table 1
  loss: 0.15                  # Source: Table 1
  delay_base_s: 0.01          # Source: Table 1
  topology_period_s: 10.0     # Source: Table 1
  delay_model: basic          # Source: §3.3.2 (basic); `enhanced` adds the wall-multipath term
  delay_distance_s: 0.01      # Reason: alpha unstated; +tau_base at the edge of range (20 m), so the
                              #   farthest link takes twice the nearest, like one retransmission.
  delay_jitter_s: 0.005       # Reason: beta unstated; jitter up to half tau_base keeps tau >= 10 ms
                              #   and the spread visible without reordering most 20 ms ticks.
  delay_wall_s: 0.005         # Reason: gamma unstated; = beta, so tau stays >= 5 ms > 0 even at the wall.
  wall_decay_per_m: 0.5       # Reason: delta_w unstated; multipath fades to 1/e 2 m off the wall and
                              #   to 8 % at 5 m, about the clearance of the cross in the tunnel.
  osc_per_m: 0.25             # Reason: f_osc unstated; a 4 m period, half the 8 m spacing, so the 8 m
                              #   and 11.3 m links of the cross see different multipath phases.
  keep_connected: true        # Reason: issue 6: when range alone splits the swarm, relay the shortest
                              #   links between the parts (flagged) rather than lose consensus.

bus:
  swarm: tunnel               # Reason: the mission name; the key is swarmgcs/tunnel/uav/<id>/state
  stale_s: 0.5                # Reason: = autopilot.telemetry_stale_s; at 50 Hz and 15 % loss 25 losses
                              #   in a row have probability 1e-21, so a stale neighbour is gone.
  listen_endpoints: ["tcp/127.0.0.1:0"]  # Reason: issue 6: loopback only (any free port) by default
  connect_endpoints: []       # Reason: issue 6: nothing leaves the machine unless configured

perception:
  r_sense_m: 25.0             # Source: Table 1
  r_blind_m: 3.0              # Source: Table 1
  fov_deg: 270.0              # Source: Table 1
  sectors: 8                  # Source: Table 1
  rate_hz: 25.0               # Reason: unstated; a depth/stereo camera streams 15-30 frames/s and 25
                              #   is every second 50 Hz tick; the field is held between frames, which
                              #   halves the avoidance cost (docs/decisions.md, "Perception frames").

autopilot:
  personality: px4            # Reason: PX4 is the more common SITL; `--personality` overrides.

# Faults on demand in the built-in emulator (sitl_bridge; none by default), for example:
# emulator:
#   faults:
#     seed: 0
#     links: [{vehicle: 2, link: 0, direction: up, loss: 0.2, latency_s: 0.05, outages_s: [[30.0, 35.0]]}]
#     failures: [{vehicle: 4, at_s: 60.0, kind: motor}]

# Issue 3: perception extras, avoidance field (§2.4.2-2.4.4) and blending (§2.5.2-2.5.3).
# The article gives none of these; each was chosen on training seeds 0-999 (docs/decisions.md,
# "Perception and avoidance", with the Monte Carlo numbers). k_OF is gains.k_f (Table 1).
avoidance:
  enabled: true               # Reason: issue 3; false flies the bare control core with only the safety
                              #   filter (issue 12): better on PX4 SIH, but on ArduPilot's jerk-limited
                              #   plants a filter acting all the time loses its margin and rings
                              #   (docs/decisions.md, "The article's avoidance field stays on").
  alpha_d_per_m: 0.35         # Source: §2.4.1, alpha_d
  w_ref_m: 3.5                # Source: §2.4.1, "detection priority sphere of about 3.5 m":
                              #   w_ij = 1/(1 + (d/3.5)^2), the "inverse quadratic" weight.
  gamma_occ: 0.95             # Reason: cos 18 deg; a 1 m sphere at 3-6 m subtends 10-20 deg.
  sector_weights: []          # Source: §2.4.1 profile (4,5: 0.18; 3,6: 0.15; 1,8: 0.12; 2,7: 0.135)
  r_safe_m: 6.0               # Reason: repulsion starts 4.3 m before d_safe = 1.7 m; < 8 m spacing.
  kappa_r_mps2: 20.0          # Reason: 0.51 kappa_r at d_safe saturates a_max = 10 m/s^2.
  repulsion_form: linear      # Reason: the printed (1 - d/r_safe)^2; the APF form lost on training seeds.
  rotation: tangential        # Reason: the printed cross product stalls behind a dead-ahead sphere.
  rotation_velocity: relative # Reason: issue 12; T about another vehicle turns v_i - v_j, so vehicles
                              #   flying together do not push each other along their motion (read as
                              #   printed, a 5x3 grid at 3 m spacing fled 1 km backwards: family mixed
                              #   training seed 29; docs/decisions.md, "Issue 12, session 9").
  kappa_t_mps2: 4.0           # Reason: a sideways push a fifth of the repulsion's peak.
  r_rot_m: 3.0                # Reason: rotation acts within ~the 3 m blind zone of the obstacle.
  kappa_w_mps2: 6.0           # Reason: at the wall, 60 % of a_max toward the centreline.
  eta_wall: 4.0               # Reason: (d/R)^4 stays under 10 % of kappa_w inside 56 % of the radius.
  kappa_g_mps2: 0.5           # Reason: a weak pull along the tunnel; tracking does the steering.
  lookahead_m: 10.0           # Reason: ~7 s ahead at the 1.5 m/s cruise.
  lookahead_lane: true        # Reason: aim at C(t*+ds) plus one's own offset, not at the centreline,
                              #   which would pull followers out of their slots.
  lambda_th: 0.8              # Reason: repulsion within ~37 deg of straight against the motion.
  mu_local: 2.0               # Reason: doubling T is enough to leave a head-on balance.
  alpha_base: [1.0, 1.0, 1.0, 1.0, 0.5]   # Reason: R, T, W, G at par; C halves stale neighbour fields.
  env_gain: [0.3, 0.3, 0.3, 0.0, 0.3]     # Source: §2.5.3, +25-35 % near obstacles (and walls for W).
  env_length_m: 5.0           # Source: §3.1.2 sigma, the article's scale for "near".
  task_gain: [0.0, 0.0, 0.0, -1.0, 0.0]   # Reason: the look-ahead fades out toward the goal.
  rho_min: 0.05               # Reason: keeps W and G alive in open tunnel; biases tracking < 0.1 m.
  lambda_obs_m2: 4.5          # Reason: rho_avoid = 0.5 at 2.5 m from a centre, 0.79 at d_safe; chosen on
                              #   training seeds 0-47 (largest worst-run clearance with p90 <= 1.25 m).
  lambda_wall_m2: 4.0         # Reason: rho_avoid = 0.08 for a follower 7 m from the wall, 0.5 at 2.4 m.
  c_density: 0.3              # Source: §2.5.3, +25-35 % avoidance weight in dense regions.
  slot_wall_m: 5.0            # Reason: issue 12; a slot the fit puts nearer the wall is felt from
                              #   5 m away (rho_form >= 0.85 on it). docs/decisions.md, session 8.
  urgent_rho: 0.5             # Reason: send at once when avoidance dominates the command...
  urgent_tolerance_mps2: 0.3  # Reason: ...and it moved by half the normal 0.6 m/s^2 tolerance.

# Issue 11: the plant sim, bench and the emulator fly, and the disturbance observer that lets
# the same controller hold its slot on any of them (docs/decisions.md, "Plant identified from
# real SITL").
plant:
  model: auto                 # Reason: the fit of the autopilot flown (autopilot.personality):
                              #   px4 -> px4_sih, ardupilot -> ardupilot (GUID_OPTIONS 48, which the
                              #   ground station sets); `ideal` is the article's point mass (§2.1).
  wind_mps: [0.0, 0.0, 0.0]   # Reason: calm; the issue's crosswind check sets [0, 3, 0].
  step_s: 0.01                # Reason: the emulator's 100 Hz physics, the fits' 10 ms delay grid.

observer:
  enabled: true               # Reason: issue 11; drag, thrust bias and wind are estimated from the
                              #   velocity telemetry and the held setpoints, and compensated.
  bandwidth_rad_s: 1.0        # Reason: settles a constant disturbance in ~5 s (zeta 1) and filters
                              #   telemetry noise above 1 rad/s; on training seeds 0-11 it tracked as
                              #   well as 2 rad/s at a lower rate (PX4 p90 0.60 vs 0.64 m, 5.95 vs
                              #   6.10 Hz), and fly at 2 rad/s sent 9.98 Hz (PX4, speedup 1).
  damping: 1.0                # Reason: critically damped, no overshoot of the estimate.
  model_delay_s: 0.1          # Reason: between the fitted delays (PX4 0.13 s, ArduPilot 0.03-0.08 s):
                              #   the nominal response need not be the autopilot's, the observer takes
                              #   up the rest; PX4's exact 0.13/0.06 s gave the same seed-42 p50.
  model_tau_s: 0.08           # Reason: likewise between the fitted lags (0.04-0.12 s horizontal).
  max_mps2: 5.0               # Reason: the estimate never asks for more than half of a_max.
  compensate: formation       # Reason: issue 12; only the blend's formation share of the estimate is
                              #   compensated, so where avoidance dominates the drag still damps the
                              #   vehicle. Full compensation left it undamped beside obstacles in narrow
                              #   bores (family narrow training seeds 0-47: p90 mean 1.59 -> 0.89 m,
                              #   worst 13.4 -> 2.6 m; docs/decisions.md, "Issue 12, session 9").
