# Seen, liquid: frictionless spheres (MuJoCo has no fluid solver).
name: water
food_type: water
property: liquid
color_rgba: [0.55, 0.75, 0.95, 0.8]
particle_radius_m: 0.005
