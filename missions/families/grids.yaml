# Scenario family "grids" (issue 12 part 1): grids of 3 x 3 up to 5 x 5 in the cross-section (the
# issue's "3 x 3 grid of nine in the article's bore" variant and up). Conventions: see article.yaml.
family: grids
base: ../tunnel.yaml          # Reason: every other value is the article mission's, with its sources

tunnel:
  length_m: [80.0, 120.0]     # Reason: the article's 80 m and up to half as long again
  base_radius_m: [20.0, 30.0] # Source: issue 12, the article's bore (20 m) up to 30 m for 5 x 5
  radius_variation: [0.1, 0.3]  # Reason: up to the article's alpha_r 0.3
  min_radius_fraction: 0.75   # Source: Table 1, r_min / R_b = 15 / 20
  bend_m: [10.0, 20.0]        # Reason: up to the article's h

obstacles:
  count: [5, 15]              # Reason: up to the article's 15
  radius_m: 1.0               # Source: §3.1.2, r_o
  min_gap_m: 2.0              # Reason: as article.yaml
  radial_fraction_max: 0.6    # Reason: as missions/tunnel.yaml
  bands: [3, 5]               # Reason: around the article's five
  band_fill: [0.3, 1.0]       # Reason: as article.yaml

formation:
  shape: [grid]               # Source: issue 12, grids up to 5 x 5
  vehicles: 9                 # Reason: unused (a grid has rows x cols vehicles)
  grid_rows: [3, 5]           # Source: issue 12, 3 x 3 up to 5 x 5
  grid_cols: [3, 5]           # Source: issue 12, as grid_rows
  spacing_m: [4.0, 8.0]       # Reason: the article's 8 m down to missions/grid25.yaml's 4 m
  wall_clearance_m: 3.0       # Reason: as article.yaml

staging:
  distance_m: 12.0            # Reason: as article.yaml
  spacing_m: 5.0              # Reason: as article.yaml
  wall_clearance_m: 1.5       # Source: issue 12 brief
