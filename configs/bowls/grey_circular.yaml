# Training only (the food-image set): small grey circular bowl, about 0.5 l. Not in any eval list.
name: grey_circular
shape: circular
inner_diameter_m: 0.11
depth_m: 0.055
wall_thickness_m: 0.005
color_rgba: [0.55, 0.55, 0.55, 1.0]
