# Probe (2026-12-25): written after the bundled policy was frozen, to estimate how it fares on bowls
# and foods nobody here trained, tuned or selected on. Never use it to train, tune or select either.
name: orange_juice
food_type: orange_juice
property: liquid
color_rgba: [0.98, 0.6, 0.1, 0.9]
particle_radius_m: 0.005
density_kg_m3: 1040
