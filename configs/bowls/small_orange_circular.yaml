# Validation only (configs/eval/validation.yaml): small orange circular bowl, about 0.3 l, smaller than
# any bowl a demonstration or a food image holds. Not in the eval's lists, not in any training set.
name: small_orange_circular
shape: circular
inner_diameter_m: 0.095
depth_m: 0.048
wall_thickness_m: 0.005
color_rgba: [0.9, 0.55, 0.15, 1.0]
