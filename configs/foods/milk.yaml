name: milk
food_type: milk
property: liquid
color_rgba: [0.98, 0.98, 0.96, 1.0]
particle_radius_m: 0.005
density_kg_m3: 1030
