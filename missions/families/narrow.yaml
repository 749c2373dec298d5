# Scenario family "narrow" (issue 12 part 1): bores of 8-12 m radius (the issue's narrow variant:
# about 9-12 m, cross at 5 m: 12 of 12 runs with a contact). Conventions: see article.yaml.
family: narrow
base: ../tunnel.yaml          # Reason: every other value is the article mission's, with its sources

tunnel:
  length_m: [80.0, 120.0]     # Reason: the article's 80 m and up to half as long again
  base_radius_m: [8.0, 12.0]  # Source: issue 12, radius from about 8 m; the narrow variant 9-12 m
  radius_variation: [0.0, 0.3]  # Reason: from a straight bore to the article's alpha_r 0.3
  min_radius_fraction: [0.75, 1.0]  # Reason: the article's r_min / R_b (0.75) up to no narrowing
  bend_m: [0.0, 20.0]         # Reason: straight up to the article's h

obstacles:
  count: [0, 10]              # Reason: fewer than the article's 15: the bore has a quarter of its section
  radius_m: [0.5, 1.0]        # Reason: the article's r_o and smaller
  min_gap_m: 2.0              # Reason: as article.yaml (>= 2 m between surfaces)
  radial_fraction_max: 0.6    # Reason: as missions/tunnel.yaml
  bands: [2, 4]               # Reason: groups spread along the bore, fewer than the article's
  band_fill: [0.3, 1.0]       # Reason: as article.yaml

formation:
  shape: [cross]              # Source: issue 12, the narrow variant flies a cross (a line of 5 at 3 m
                              #   leaves < 3 m to the wall of an 8 m bore)
  vehicles: [3, 5]            # Reason: a cross of 5 (the article's) and fewer: more do not fit
  grid_rows: 3                # Reason: unused (no grid in this family)
  grid_cols: 3                # Reason: unused (no grid in this family)
  spacing_m: [3.0, 5.0]       # Source: issue 12, 5 m in the narrow variant; Reason: from 3 m
  wall_clearance_m: 3.0       # Reason: as article.yaml

staging:
  distance_m: 12.0            # Reason: as article.yaml
  spacing_m: 4.0              # Reason: 4 m (not 5) puts 3-4 abreast in an 8 m bore, >= 3 m apart
  wall_clearance_m: 1.5       # Source: issue 12 brief
