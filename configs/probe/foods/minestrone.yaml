# Probe (2026-12-25): written after the bundled policy was frozen, to estimate how it fares on bowls
# and foods nobody here trained, tuned or selected on. Never use it to train, tune or select either.
name: minestrone
food_type: minestrone
property: mixture
color_rgba: [0.75, 0.3, 0.2, 0.85]
particle_radius_m: 0.005
solids:
  fraction: 0.3
  particle_radius_m: 0.008
  color_rgba: [0.3, 0.65, 0.25, 1.0]
