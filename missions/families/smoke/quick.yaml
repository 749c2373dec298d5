# Scenario family "quick" (issue 12 part 1): a short, small family for tests and smoke runs (a run
# takes about a second of CPU): 30-40 m of the article's bore, three vehicles, 0-3 obstacles.
# Outside the issue's ranges on purpose (length); not one of the families to report on, so it
# lives in a subfolder that `bench missions/families/` does not read. Conventions: ../article.yaml.
family: quick
base: ../../tunnel.yaml       # Reason: every other value is the article mission's, with its sources

tunnel:
  length_m: [30.0, 40.0]      # Reason: short, so a run is quick; > the two 10 m end margins
  base_radius_m: [12.0, 20.0] # Reason: from narrow up to the article's R_b 20 m
  radius_variation: [0.0, 0.3]  # Reason: from a straight bore to the article's alpha_r 0.3
  min_radius_fraction: 0.75   # Source: Table 1, r_min / R_b = 15 / 20
  bend_m: [0.0, 5.0]          # Reason: a gentle bend in a short bore

obstacles:
  count: [0, 3]               # Reason: a few, so avoidance runs too
  radius_m: 1.0               # Source: §3.1.2, r_o
  min_gap_m: 2.0              # Reason: as article.yaml
  radial_fraction_max: 0.6    # Reason: as missions/tunnel.yaml
  bands: 1                    # Reason: one group in the short middle
  band_fill: 1.0              # Reason: the whole middle

formation:
  shape: [line, vee, column]  # Reason: shapes of three
  vehicles: 3                 # Reason: the least that has a shape
  grid_rows: 3                # Reason: unused (no grid in this family)
  grid_cols: 3                # Reason: unused (no grid in this family)
  spacing_m: [4.0, 6.0]       # Reason: small formations that fit a 12 m bore
  wall_clearance_m: 3.0       # Reason: as article.yaml

staging:
  distance_m: 12.0            # Reason: as article.yaml
  spacing_m: 5.0              # Reason: as article.yaml
  wall_clearance_m: 1.5       # Source: issue 12 brief
