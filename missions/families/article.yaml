# Scenario family "article" (issue 12 part 1): the article's tunnel and obstacle groups, the
# formation varied. Keys and draws: swarmgcs/mission/family_schema.py; the generator's rules:
# docs/decisions.md, "Scenario families (issue 12 part 1)". A number is fixed, [lo, hi] is drawn
# uniformly, {one_of: [...]} is a choice. "Source:" = the article or the issue gives the value;
# "Reason:" = the project's choice. Generate one: swarmgcs family THIS --seed S --out m.yaml.
family: article
base: ../tunnel.yaml          # Reason: every other value is the article mission's, with its sources

tunnel:
  length_m: 80.0              # Source: Table 1, P_e - P_s
  base_radius_m: 20.0         # Source: Table 1, R_b
  radius_variation: 0.3       # Source: Table 1, alpha_r
  min_radius_fraction: 0.75   # Source: Table 1, r_min / R_b = 15 / 20
  bend_m: 20.0                # Source: Table 1, h

obstacles:
  count: 15                   # Source: §3.1.2, 15 obstacles in four groups
  radius_m: 1.0               # Source: §3.1.2, r_o
  min_gap_m: 2.0              # Reason: missions/tunnel.yaml's 4 m centre spacing less 2 r_o
  radial_fraction_max: 0.6    # Reason: as missions/tunnel.yaml (the band the formation sweeps)
  bands: [3, 5]               # Reason: the article's groups (five bands in missions/tunnel.yaml), varied
  band_fill: [0.3, 1.0]       # Reason: bands 4-20 m long, as the article's (4-20 m of their share)

formation:
  shape: [cross, line, vee, grid]   # Reason: the issue's shapes that lie across the bore, and the V
  vehicles: [3, 7]            # Reason: the article's 5, from 3 (the least that has a shape) to 7 (9 in a grid)
  grid_rows: 3                # Reason: the issue's 3 x 3 grid of nine in the article's bore
  grid_cols: 3                # Reason: as grid_rows
  spacing_m: [4.0, 8.0]       # Reason: the article's 8 m (Table 1) down to 4 m, where a V of 7 still fits
  wall_clearance_m: 3.0       # Reason: the formation p90 target (2.5 m) plus r_uav (0.5 m) from the wall

staging:
  distance_m: 12.0            # Reason: missions/tunnel.yaml, 12 m before the entrance plane
  spacing_m: 5.0              # Reason: missions/tunnel.yaml, line abreast 5 m apart
  wall_clearance_m: 1.5       # Source: issue 12 brief, >= 1.5 m inside the extended wall
