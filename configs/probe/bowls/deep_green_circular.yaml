# Probe (2026-12-25): written after the bundled policy was frozen, to estimate how it fares on bowls
# and foods nobody here trained, tuned or selected on. Never use it to train, tune or select either.
name: deep_green_circular
shape: circular
inner_diameter_m: 0.11
depth_m: 0.08
wall_thickness_m: 0.005
color_rgba: [0.1, 0.35, 0.15, 1.0]
