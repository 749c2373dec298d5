# Scenario family "dense" (issue 12 part 1): the article's bore with 25-40 obstacles (the issue's
# "25 obstacles instead of 15" variant and up to its 40). Conventions: see article.yaml.
family: dense
base: ../tunnel.yaml          # Reason: every other value is the article mission's, with its sources

tunnel:
  length_m: [80.0, 100.0]     # Reason: the article's 80 m and a little longer
  base_radius_m: [18.0, 22.0] # Reason: around the article's R_b 20 m
  radius_variation: 0.3       # Source: Table 1, alpha_r
  min_radius_fraction: 0.75   # Source: Table 1, r_min / R_b = 15 / 20
  bend_m: [10.0, 20.0]        # Reason: up to the article's h

obstacles:
  count: [25, 40]             # Source: issue 12, 25 obstacles; up to 40
  radius_m: [0.5, 1.0]        # Reason: the article's r_o and smaller, so 40 still leave gaps
  min_gap_m: [1.5, 2.5]       # Reason: around the article's 2 m between surfaces; 1.5 m > a vehicle (1 m)
  radial_fraction_max: 0.6    # Reason: as missions/tunnel.yaml
  bands: [4, 6]               # Reason: around the article's five
  band_fill: [0.5, 1.0]       # Reason: wider bands than article.yaml's: more obstacles to place

formation:
  shape: [cross]              # Source: §3.1.4, the article's cross
  vehicles: 5                 # Source: §3.1.4, five UAVs
  grid_rows: 3                # Reason: unused (no grid in this family)
  grid_cols: 3                # Reason: unused (no grid in this family)
  spacing_m: [6.0, 8.0]       # Reason: the article's 8 m (Table 1) and a little tighter
  wall_clearance_m: 3.0       # Reason: as article.yaml

staging:
  distance_m: 12.0            # Reason: as article.yaml
  spacing_m: 5.0              # Reason: as article.yaml
  wall_clearance_m: 1.5       # Source: issue 12 brief
