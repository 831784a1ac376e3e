# Probe (2026-12-25): written after the bundled policy was frozen, to estimate how it fares on bowls
# and foods nobody here trained, tuned or selected on. Never use it to train, tune or select either.
name: wide_shallow_pink
shape: circular
inner_diameter_m: 0.18
depth_m: 0.045
wall_thickness_m: 0.006
color_rgba: [0.95, 0.6, 0.7, 1.0]
