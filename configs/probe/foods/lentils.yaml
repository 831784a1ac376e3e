# Probe (2026-12-25): written after the bundled policy was frozen, to estimate how it fares on bowls
# and foods nobody here trained, tuned or selected on. Never use it to train, tune or select either.
name: lentils
food_type: lentils
property: granular
color_rgba: [0.55, 0.35, 0.2, 1.0]
particle_radius_m: 0.0035
density_kg_m3: 850
friction: 0.7
