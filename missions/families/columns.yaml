# Scenario family "columns" (issue 12 part 1): a column along the tunnel, leader in front, 3-8
# vehicles. A straight column cuts the inside of a bend (its tail off the centreline by about
# L^2 kappa / 2), so the bends are gentler than the article's. Conventions: see article.yaml.
family: columns
base: ../tunnel.yaml          # Reason: every other value is the article mission's, with its sources

tunnel:
  length_m: [100.0, 200.0]    # Reason: room for a column of up to 50 m ahead of the goal
  base_radius_m: [10.0, 20.0] # Reason: a column needs no width: narrow bores to the article's
  radius_variation: [0.0, 0.3]  # Reason: from a straight bore to the article's alpha_r 0.3
  min_radius_fraction: [0.75, 1.0]  # Reason: the article's 0.75 up to no narrowing
  bend_m: [0.0, 15.0]         # Reason: curvature 8h/L^2 <= 0.012 1/m keeps a 30 m column's tail ~5 m off axis

obstacles:
  count: [5, 20]              # Reason: around the article's 15
  radius_m: 1.0               # Source: §3.1.2, r_o
  min_gap_m: 2.0              # Reason: as article.yaml
  radial_fraction_max: 0.6    # Reason: as missions/tunnel.yaml
  bands: [3, 6]               # Reason: around the article's five
  band_fill: [0.3, 1.0]       # Reason: as article.yaml

formation:
  shape: [column]             # Source: issue 12, a column
  vehicles: [3, 8]            # Reason: 3 up to 8 in single file
  grid_rows: 3                # Reason: unused (no grid in this family)
  grid_cols: 3                # Reason: unused (no grid in this family)
  spacing_m: [4.0, 8.0]       # Reason: the article's 8 m down to 4 m
  wall_clearance_m: 3.0       # Reason: as article.yaml

staging:
  distance_m: 12.0            # Reason: as article.yaml
  spacing_m: 5.0              # Reason: as article.yaml
  wall_clearance_m: 1.5       # Source: issue 12 brief
