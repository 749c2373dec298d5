# Scenario family "mixed" (issue 12 part 1): everything across the issue's whole ranges at once
# (bore 8-30 m, 80-300 m long, 0-40 obstacles, every shape, 3-25 vehicles). Many of its draws do
# NOT fit their bore (params.fits false): what the pre-flight check of issue 12 part 3 must
# refuse with the numbers. Conventions: see article.yaml.
family: mixed
base: ../tunnel.yaml          # Reason: every other value is the article mission's, with its sources

tunnel:
  length_m: [80.0, 300.0]     # Source: issue 12, length 80-300 m
  base_radius_m: [8.0, 30.0]  # Source: issue 12, radius about 8-30 m
  radius_variation: [0.0, 0.3]  # Reason: from a straight bore to the article's alpha_r 0.3
  min_radius_fraction: [0.75, 1.0]  # Reason: the article's 0.75 up to no narrowing
  bend_m: [0.0, 40.0]         # Source: issue 12, bends up to the 40 m variant's

obstacles:
  count: [0, 40]              # Source: issue 12, 0-40 obstacles
  radius_m: [0.5, 1.5]        # Reason: around the article's r_o 1 m
  min_gap_m: [1.5, 4.0]       # Reason: 1.5 m (> a vehicle) up to twice the article's 2 m
  radial_fraction_max: [0.4, 0.7]  # Reason: around missions/tunnel.yaml's 0.6
  bands: [1, 8]               # Reason: one group up to about one per 40 m
  band_fill: [0.3, 1.0]       # Reason: as article.yaml

formation:
  shape: [cross, line, column, vee, grid]  # Source: issue 12, every shape
  vehicles: [3, 25]           # Source: issue 12, 3-25 vehicles
  grid_rows: [3, 5]           # Source: issue 12, grids up to 5 x 5
  grid_cols: [3, 5]           # Source: issue 12, as grid_rows
  spacing_m: [3.0, 8.0]       # Reason: the article's 8 m down to 3 m
  wall_clearance_m: 3.0       # Reason: as article.yaml

staging:
  distance_m: 12.0            # Reason: as article.yaml
  spacing_m: 5.0              # Reason: as article.yaml
  wall_clearance_m: 1.5       # Source: issue 12 brief
