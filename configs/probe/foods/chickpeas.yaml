# Probe (2026-12-25): written after the bundled policy was frozen, to estimate how it fares on bowls
# and foods nobody here trained, tuned or selected on. Never use it to train, tune or select either.
name: chickpeas
food_type: chickpeas
property: granular
color_rgba: [0.85, 0.72, 0.45, 1.0]
particle_radius_m: 0.007
density_kg_m3: 700
friction: 0.6
