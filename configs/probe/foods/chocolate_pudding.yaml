# Probe (2026-12-25): written after the bundled policy was frozen, to estimate how it fares on bowls
# and foods nobody here trained, tuned or selected on. Never use it to train, tune or select either.
name: chocolate_pudding
food_type: pudding
property: semi_solid
color_rgba: [0.35, 0.2, 0.12, 1.0]
particle_radius_m: 0.005
cohesion: 1.2
joint_damping: 0.003
