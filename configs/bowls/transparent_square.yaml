# Unseen: transparent square bowl (inner side 0.12 m), about 0.86 l.
name: transparent_square
shape: square
inner_diameter_m: 0.12
depth_m: 0.06
wall_thickness_m: 0.005
color_rgba: [0.8, 0.9, 0.95, 0.3]
