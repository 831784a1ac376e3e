# Probe (2026-12-25): written after the bundled policy was frozen, to estimate how it fares on bowls
# and foods nobody here trained, tuned or selected on. Never use it to train, tune or select either.
name: yellow_square
shape: square
inner_diameter_m: 0.14
depth_m: 0.06
wall_thickness_m: 0.006
color_rgba: [0.95, 0.85, 0.2, 1.0]
