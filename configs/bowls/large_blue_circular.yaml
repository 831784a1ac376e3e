# Unseen: large blue circular bowl, about 1.4 l.
name: large_blue_circular
shape: circular
inner_diameter_m: 0.16
depth_m: 0.07
wall_thickness_m: 0.007
color_rgba: [0.15, 0.3, 0.8, 1.0]
