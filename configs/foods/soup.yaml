# Mixture: a liquid with solid pieces.
name: soup
food_type: soup
property: mixture
color_rgba: [0.8, 0.5, 0.2, 0.85]
particle_radius_m: 0.005
solids:
  fraction: 0.2
  particle_radius_m: 0.007
  color_rgba: [0.95, 0.6, 0.1, 1.0]
