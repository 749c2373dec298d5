# Scenario family "vees" (issue 12 part 1): a V, the leader at the apex, the arms back-left and
# back-right at 45 degrees, 3-9 vehicles. Conventions: see article.yaml.
family: vees
base: ../tunnel.yaml          # Reason: every other value is the article mission's, with its sources

tunnel:
  length_m: [80.0, 150.0]     # Reason: the article's 80 m and up to nearly twice
  base_radius_m: [18.0, 30.0] # Reason: a V needs width: from 18 m to 30 m
  radius_variation: [0.0, 0.3]  # Reason: from a straight bore to the article's alpha_r 0.3
  min_radius_fraction: [0.75, 1.0]  # Reason: the article's 0.75 up to no narrowing
  bend_m: [0.0, 20.0]         # Reason: up to the article's h

obstacles:
  count: [5, 20]              # Reason: around the article's 15
  radius_m: 1.0               # Source: §3.1.2, r_o
  min_gap_m: 2.0              # Reason: as article.yaml
  radial_fraction_max: 0.6    # Reason: as missions/tunnel.yaml
  bands: [3, 6]               # Reason: around the article's five
  band_fill: [0.3, 1.0]       # Reason: as article.yaml

formation:
  shape: [vee]                # Source: issue 12, a V
  vehicles: [3, 7]            # Reason: 3 up to 7 (3 on each arm): a V of 9 is 32 m wide at 4 m
  grid_rows: 3                # Reason: unused (no grid in this family)
  grid_cols: 3                # Reason: unused (no grid in this family)
  spacing_m: [4.0, 7.0]       # Reason: 4 m up to 7 m (a wingman sqrt(2) spacings off)
  wall_clearance_m: 3.0       # Reason: as article.yaml

staging:
  distance_m: 12.0            # Reason: as article.yaml
  spacing_m: 5.0              # Reason: as article.yaml
  wall_clearance_m: 1.5       # Source: issue 12 brief
