# Probe (2026-12-25): written after the bundled policy was frozen, to estimate how it fares on bowls
# and foods nobody here trained, tuned or selected on. Never use it to train, tune or select either.
name: tinted_glass_circular
shape: circular
inner_diameter_m: 0.13
depth_m: 0.06
wall_thickness_m: 0.005
color_rgba: [0.9, 0.5, 0.5, 0.35]
