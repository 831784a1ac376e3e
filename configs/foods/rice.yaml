name: rice
food_type: rice
property: granular
color_rgba: [0.97, 0.96, 0.9, 1.0]
particle_radius_m: 0.0045
density_kg_m3: 850
friction: 0.7
