# The paper's seen bowl: white, circular, 0.74 US quart (700 ml).
# pi * 0.06^2 * 0.062 = 0.701 l
name: white_circular
shape: circular
inner_diameter_m: 0.12
depth_m: 0.062
wall_thickness_m: 0.006
color_rgba: [0.95, 0.95, 0.93, 1.0]
