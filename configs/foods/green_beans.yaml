name: green_beans
food_type: green_beans
property: granular
color_rgba: [0.35, 0.6, 0.25, 1.0]
particle_radius_m: 0.005
density_kg_m3: 800
friction: 0.6
