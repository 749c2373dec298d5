# Scenario family "long" (issue 12 part 1): 180-300 m tunnels with bends up to 40 m (the issue's
# "180 m tunnel with a 40 m bend" variant). Conventions: see article.yaml.
family: long
base: ../tunnel.yaml          # Reason: every other value is the article mission's, with its sources

tunnel:
  length_m: [180.0, 300.0]    # Source: issue 12, the 180 m variant; length up to 300 m
  base_radius_m: [18.0, 25.0] # Reason: around the article's R_b 20 m
  radius_variation: [0.0, 0.3]  # Reason: from a straight bore to the article's alpha_r 0.3
  min_radius_fraction: [0.75, 1.0]  # Reason: the article's 0.75 up to no narrowing
  bend_m: [20.0, 40.0]        # Source: issue 12, the 40 m bend; from the article's 20 m

obstacles:
  count: [15, 30]             # Reason: the article's 15 up to as many per metre in 160 m
  radius_m: 1.0               # Source: §3.1.2, r_o
  min_gap_m: 2.0              # Reason: as article.yaml
  radial_fraction_max: 0.6    # Reason: as missions/tunnel.yaml
  bands: [4, 8]               # Reason: about one group per 40 m, as the article's five in 80 m
  band_fill: [0.3, 1.0]       # Reason: as article.yaml

formation:
  shape: [cross, vee]         # Reason: the article's cross, and a V that turns with the bends
  vehicles: 5                 # Reason: the article's 5 (a V of 7 leaves the bore in 40 m bends)
  grid_rows: 3                # Reason: unused (no grid in this family)
  grid_cols: 3                # Reason: unused (no grid in this family)
  spacing_m: [5.0, 8.0]       # Reason: the article's 8 m (Table 1) down to the narrow variant's 5 m
  wall_clearance_m: 3.0       # Reason: as article.yaml

staging:
  distance_m: 12.0            # Reason: as article.yaml
  spacing_m: 5.0              # Reason: as article.yaml
  wall_clearance_m: 1.5       # Source: issue 12 brief
