# Scenario family "large" (issue 12 part 1): 13-25 vehicles, grids of 4 x 4 to 5 x 5 and crosses
# of 13-17, in wide bores. Conventions: see article.yaml.
family: large
base: ../tunnel.yaml          # Reason: every other value is the article mission's, with its sources

tunnel:
  length_m: [80.0, 120.0]     # Reason: the article's 80 m and up to half as long again
  base_radius_m: [25.0, 30.0] # Source: issue 12, radius up to about 30 m; missions/grid25.yaml's 30 m
  radius_variation: [0.1, 0.2]  # Reason: missions/grid25.yaml's 0.2 and milder
  min_radius_fraction: [0.8, 0.9]  # Reason: missions/grid25.yaml's 25 / 30 and thereabouts
  bend_m: [10.0, 20.0]        # Reason: up to the article's h (the generator caps it for R 30)

obstacles:
  count: [5, 15]              # Reason: up to the article's 15
  radius_m: 1.0               # Source: §3.1.2, r_o
  min_gap_m: 2.0              # Reason: as article.yaml
  radial_fraction_max: 0.6    # Reason: as missions/tunnel.yaml
  bands: [3, 5]               # Reason: around the article's five
  band_fill: [0.3, 1.0]       # Reason: as article.yaml

formation:
  shape: [grid, cross]        # Reason: the shapes that hold many vehicles in a bore's section
  vehicles: [13, 17]          # Reason: a cross of 13-17 (arms of 3-4); more do not fit R 30 at 4 m
  grid_rows: [4, 5]           # Source: issue 12, up to 5 x 5 (25 vehicles)
  grid_cols: [4, 5]           # Source: issue 12, as grid_rows
  spacing_m: [4.0, 6.0]       # Reason: missions/grid25.yaml's 4 m up to 6 m
  wall_clearance_m: 3.0       # Reason: as article.yaml

staging:
  distance_m: 12.0            # Reason: as article.yaml
  spacing_m: 5.0              # Reason: as article.yaml
  wall_clearance_m: 1.5       # Source: issue 12 brief
