# Training only (the food-image set): red circular bowl, about 1.0 l. Not in any eval list.
name: red_circular
shape: circular
inner_diameter_m: 0.14
depth_m: 0.065
wall_thickness_m: 0.006
color_rgba: [0.75, 0.2, 0.15, 1.0]
