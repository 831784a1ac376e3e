# The target puts the spoon inside the bowl wall: braked before the margin.
name: target_inside_bowl_wall
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 3.0
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.2, q: [1.304, -0.928, 1.457, 1.011, 1.048, 0.063]}
expect:
  interventions: {certify: 1}
