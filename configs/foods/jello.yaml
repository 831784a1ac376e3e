# Seen, semi-solid: cohesive particles (MuJoCo flex "jello" jammed and was never scooped).
name: jello
food_type: jello
property: semi_solid
color_rgba: [0.85, 0.1, 0.15, 0.9]
particle_radius_m: 0.005
cohesion: 1.0
