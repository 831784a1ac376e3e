# Seen, granular: cereal pieces (O-shaped, about 1 cm) as frictional spheres.
name: cereal
food_type: cereal
property: granular
color_rgba: [0.85, 0.65, 0.3, 1.0]
particle_radius_m: 0.005
density_kg_m3: 400
friction: 0.9
