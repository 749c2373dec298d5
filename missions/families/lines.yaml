# Scenario family "lines" (issue 12 part 1): a line abreast in the cross-section, 3-9 vehicles.
# Conventions: see article.yaml.
family: lines
base: ../tunnel.yaml          # Reason: every other value is the article mission's, with its sources

tunnel:
  length_m: [80.0, 150.0]     # Reason: the article's 80 m and up to nearly twice
  base_radius_m: [15.0, 30.0] # Reason: a line needs width: from 15 m (3 abreast) to 30 m
  radius_variation: [0.0, 0.3]  # Reason: from a straight bore to the article's alpha_r 0.3
  min_radius_fraction: [0.75, 1.0]  # Reason: the article's 0.75 up to no narrowing
  bend_m: [0.0, 20.0]         # Reason: up to the article's h

obstacles:
  count: [5, 20]              # Reason: around the article's 15
  radius_m: [0.5, 1.5]        # Reason: around the article's r_o 1 m
  min_gap_m: 2.0              # Reason: as article.yaml
  radial_fraction_max: 0.6    # Reason: as missions/tunnel.yaml
  bands: [3, 6]               # Reason: around the article's five
  band_fill: [0.3, 1.0]       # Reason: as article.yaml

formation:
  shape: [line]               # Source: issue 12, a line
  vehicles: [3, 9]            # Reason: 3 abreast up to 9 (4 each side of the leader)
  grid_rows: 3                # Reason: unused (no grid in this family)
  grid_cols: 3                # Reason: unused (no grid in this family)
  spacing_m: [3.0, 6.0]       # Reason: 3 m (>= d_safe 1.7 m at sigma 0.75) up to 6 m
  wall_clearance_m: 3.0       # Reason: as article.yaml

staging:
  distance_m: 12.0            # Reason: as article.yaml
  spacing_m: 5.0              # Reason: as article.yaml
  wall_clearance_m: 1.5       # Source: issue 12 brief
