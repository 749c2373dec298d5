# Scenario family "wide" (issue 12 part 1): bores of 20-30 m radius with bigger formations.
# Conventions: see article.yaml.
family: wide
base: ../tunnel.yaml          # Reason: every other value is the article mission's, with its sources

tunnel:
  length_m: [80.0, 120.0]     # Reason: the article's 80 m and up to half as long again
  base_radius_m: [20.0, 30.0] # Source: issue 12, radius up to about 30 m
  radius_variation: [0.1, 0.3]  # Reason: up to the article's alpha_r 0.3
  min_radius_fraction: [0.75, 0.9]  # Reason: the article's 0.75 up to a milder narrowing
  bend_m: [0.0, 20.0]         # Reason: straight up to the article's h (the generator caps it for R 30)

obstacles:
  count: [10, 20]             # Reason: around the article's 15
  radius_m: [0.5, 1.5]        # Reason: around the article's r_o 1 m
  min_gap_m: [2.0, 4.0]       # Reason: the article's 2 m between surfaces and sparser
  radial_fraction_max: 0.6    # Reason: as missions/tunnel.yaml
  bands: [3, 6]               # Reason: around the article's five
  band_fill: [0.3, 1.0]       # Reason: as article.yaml

formation:
  shape: [cross, grid]        # Reason: the shapes that use a wide cross-section (lines: lines.yaml)
  vehicles: [5, 13]           # Reason: the article's 5 up to a cross of 13 (arms of 3)
  grid_rows: [3, 4]           # Reason: 3 x 3 to 4 x 4 (5 x 5 in grids.yaml, large.yaml)
  grid_cols: [3, 4]           # Reason: as grid_rows
  spacing_m: [5.0, 10.0]      # Reason: around the article's 8 m, scaled up with the bore
  wall_clearance_m: 3.0       # Reason: as article.yaml

staging:
  distance_m: 12.0            # Reason: as article.yaml
  spacing_m: 5.0              # Reason: as article.yaml
  wall_clearance_m: 1.5       # Source: issue 12 brief
