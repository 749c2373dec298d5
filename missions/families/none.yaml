# Scenario family "none" (issue 12 part 1): no obstacles; bores and formations varied. Isolates
# the bore: what the walls, the bends and the formation do without avoidance of obstacles.
# Conventions: see article.yaml.
family: none
base: ../tunnel.yaml          # Reason: every other value is the article mission's, with its sources

tunnel:
  length_m: [80.0, 200.0]     # Source: issue 12, lengths from the article's 80 m
  base_radius_m: [15.0, 30.0] # Source: issue 12, radius up to about 30 m (8-12 m in narrow.yaml)
  radius_variation: [0.0, 0.3]  # Reason: from a straight bore to the article's alpha_r 0.3
  min_radius_fraction: [0.75, 1.0]  # Reason: the article's 0.75 up to no narrowing
  bend_m: [0.0, 30.0]         # Reason: straight up to 1.5 times the article's h

obstacles:
  count: 0                    # Reason: the family's point: no obstacles
  radius_m: 1.0               # Reason: unused (no obstacles)
  min_gap_m: 2.0              # Reason: unused (no obstacles)
  radial_fraction_max: 0.6    # Reason: unused (no obstacles)
  bands: 1                    # Reason: unused (no obstacles)
  band_fill: 1.0              # Reason: unused (no obstacles)

formation:
  shape: [cross, line, column, vee, grid]  # Source: issue 12, every shape
  vehicles: [3, 8]            # Reason: the article's 5 and up to 8 (9-16 in a grid)
  grid_rows: [3, 4]           # Reason: 3 x 3 to 4 x 4 (5 x 5 in grids.yaml, large.yaml)
  grid_cols: [3, 4]           # Reason: as grid_rows
  spacing_m: [3.0, 8.0]       # Reason: the article's 8 m down to 3 m (>= d_safe 1.7 m at sigma 0.75)
  wall_clearance_m: 3.0       # Reason: as article.yaml

staging:
  distance_m: 12.0            # Reason: as article.yaml
  spacing_m: 5.0              # Reason: as article.yaml
  wall_clearance_m: 1.5       # Source: issue 12 brief
