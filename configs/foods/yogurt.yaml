name: yogurt
food_type: yogurt
property: semi_solid
color_rgba: [0.97, 0.95, 0.9, 1.0]
particle_radius_m: 0.005
cohesion: 0.8
joint_damping: 0.002
