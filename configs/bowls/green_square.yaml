# Training only (the food-image set): green square bowl (inner side 0.11 m), about 0.67 l. Not in any eval list.
name: green_square
shape: square
inner_diameter_m: 0.11
depth_m: 0.055
wall_thickness_m: 0.005
color_rgba: [0.3, 0.6, 0.3, 1.0]
