# Unseen: small blue circular bowl, about 0.39 l.
name: small_blue_circular
shape: circular
inner_diameter_m: 0.10
depth_m: 0.05
wall_thickness_m: 0.005
color_rgba: [0.2, 0.45, 0.9, 1.0]
