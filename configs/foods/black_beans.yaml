name: black_beans
food_type: black_beans
property: granular
color_rgba: [0.1, 0.08, 0.08, 1.0]
particle_radius_m: 0.005
density_kg_m3: 800
friction: 0.6
