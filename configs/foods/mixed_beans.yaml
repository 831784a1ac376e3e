# Black, green and yellow beans together: granular, colour drawn per particle from this
# food's colour and those of the three beans (see imrl_ctrl/sim/foods.py).
name: mixed_beans
food_type: mixed_beans
property: granular
color_rgba: [0.45, 0.5, 0.25, 1.0]
particle_radius_m: 0.005
density_kg_m3: 800
friction: 0.6
