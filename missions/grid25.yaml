# A 25-vehicle swarm for the ground station's scale benchmark (tools/bench_fly.py, issue 5):
# a 5 x 5 grid at 4 m spacing, leader UAV 13 in the centre, in a wider version of the article's
# tunnel. Every value not restated here is the article's (see missions/tunnel.yaml for sources).
# Reason (design): 25 vehicles need a wider bore: R_b 30 m, r_min 25 m keep the grid's 8 m
# half-width 17 m from the wall; no obstacles: the benchmark measures the ground station's
# timing, not avoidance. Staging: the grid at 6 m spacing (not yet in formation), 12 m before
# the entrance plane on its axis; homes on a 6 m ground grid 12-36 m behind that, so each vehicle
# takes off at its own point and the staging phase flies it to its staging position.
name: grid25
seed: 0                       # Reason: no obstacles, the seed does not matter

origin:
  lat_deg: 47.397742          # Reason: PX4 SITL's default home, as missions/tunnel.yaml
  lon_deg: 8.545594           # Reason: as lat_deg
  alt_m: 488.0                # Reason: as lat_deg
  x_bearing_deg: 0.0          # Reason: as missions/tunnel.yaml

tunnel:
  start_m: [10.0, 0.0, 40.0]  # Reason: the article's P_s raised to the bore's centre height
  end_m: [90.0, 0.0, 40.0]    # Reason: as start_m
  bend_m: 20.0                # Source: Table 1, h
  base_radius_m: 30.0         # Reason: room for the 16 m wide grid (see above)
  radius_variation: 0.2       # Reason: keeps r >= 25 m
  min_radius_m: 25.0          # Reason: 17 m from the grid's corners to the wall
  mesh_path_points: 80        # Source: Table 1
  mesh_segments: 30           # Source: Table 1

obstacles:
  bands: []                   # Reason: timing benchmark, no obstacles

fly_to:                       # staging and the finish follow a speed-limited reference (issue 11)
  speed_mps: 1.5              # Reason: as missions/tunnel.yaml (the leader's cruise speed)
  accel_mps2: 0.5             # Reason: as missions/tunnel.yaml (the leader's ramp)

formation:
  leader_id: 13               # Reason: the grid's centre
  spacing_m: 4.0              # Reason: issue 5 asks for a 5 x 5 grid at 4 m
  ref_radius_m: 30.0          # Reason: = R_b, as in missions/tunnel.yaml

vehicles:
  - {id: 1, slot: [0.0, -2.0, -2.0], home_m: [1.51, -25.46, 0.0], staging_m: [10.00, -16.97, 28.00]}
  - {id: 2, slot: [0.0, -1.0, -2.0], home_m: [-2.73, -21.21, 0.0], staging_m: [5.76, -12.73, 28.00]}
  - {id: 3, slot: [0.0, 0.0, -2.0], home_m: [-6.97, -16.97, 0.0], staging_m: [1.51, -8.49, 28.00]}
  - {id: 4, slot: [0.0, 1.0, -2.0], home_m: [-11.21, -12.73, 0.0], staging_m: [-2.73, -4.24, 28.00]}
  - {id: 5, slot: [0.0, 2.0, -2.0], home_m: [-15.46, -8.49, 0.0], staging_m: [-6.97, 0.00, 28.00]}
  - {id: 6, slot: [0.0, -2.0, -1.0], home_m: [-2.73, -29.70, 0.0], staging_m: [10.00, -16.97, 34.00]}
  - {id: 7, slot: [0.0, -1.0, -1.0], home_m: [-6.97, -25.46, 0.0], staging_m: [5.76, -12.73, 34.00]}
  - {id: 8, slot: [0.0, 0.0, -1.0], home_m: [-11.21, -21.21, 0.0], staging_m: [1.51, -8.49, 34.00]}
  - {id: 9, slot: [0.0, 1.0, -1.0], home_m: [-15.46, -16.97, 0.0], staging_m: [-2.73, -4.24, 34.00]}
  - {id: 10, slot: [0.0, 2.0, -1.0], home_m: [-19.70, -12.73, 0.0], staging_m: [-6.97, 0.00, 34.00]}
  - {id: 11, slot: [0.0, -2.0, 0.0], home_m: [-6.97, -33.94, 0.0], staging_m: [10.00, -16.97, 40.00]}
  - {id: 12, slot: [0.0, -1.0, 0.0], home_m: [-11.21, -29.70, 0.0], staging_m: [5.76, -12.73, 40.00]}
  - {id: 13, slot: [0.0, 0.0, 0.0], home_m: [-15.46, -25.46, 0.0], staging_m: [1.51, -8.49, 40.00]}
  - {id: 14, slot: [0.0, 1.0, 0.0], home_m: [-19.70, -21.21, 0.0], staging_m: [-2.73, -4.24, 40.00]}
  - {id: 15, slot: [0.0, 2.0, 0.0], home_m: [-23.94, -16.97, 0.0], staging_m: [-6.97, 0.00, 40.00]}
  - {id: 16, slot: [0.0, -2.0, 1.0], home_m: [-11.21, -38.18, 0.0], staging_m: [10.00, -16.97, 46.00]}
  - {id: 17, slot: [0.0, -1.0, 1.0], home_m: [-15.46, -33.94, 0.0], staging_m: [5.76, -12.73, 46.00]}
  - {id: 18, slot: [0.0, 0.0, 1.0], home_m: [-19.70, -29.70, 0.0], staging_m: [1.51, -8.49, 46.00]}
  - {id: 19, slot: [0.0, 1.0, 1.0], home_m: [-23.94, -25.46, 0.0], staging_m: [-2.73, -4.24, 46.00]}
  - {id: 20, slot: [0.0, 2.0, 1.0], home_m: [-28.18, -21.21, 0.0], staging_m: [-6.97, 0.00, 46.00]}
  - {id: 21, slot: [0.0, -2.0, 2.0], home_m: [-15.46, -42.43, 0.0], staging_m: [10.00, -16.97, 52.00]}
  - {id: 22, slot: [0.0, -1.0, 2.0], home_m: [-19.70, -38.18, 0.0], staging_m: [5.76, -12.73, 52.00]}
  - {id: 23, slot: [0.0, 0.0, 2.0], home_m: [-23.94, -33.94, 0.0], staging_m: [1.51, -8.49, 52.00]}
  - {id: 24, slot: [0.0, 1.0, 2.0], home_m: [-28.18, -29.70, 0.0], staging_m: [-2.73, -4.24, 52.00]}
  - {id: 25, slot: [0.0, 2.0, 2.0], home_m: [-32.43, -25.46, 0.0], staging_m: [-6.97, 0.00, 52.00]}
