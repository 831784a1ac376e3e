name: yellow_beans
food_type: yellow_beans
property: granular
color_rgba: [0.9, 0.8, 0.3, 1.0]
particle_radius_m: 0.005
density_kg_m3: 800
friction: 0.6
