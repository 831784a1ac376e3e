# The transparent square bowl: a target into its wall.
name: square_bowl_wall
bowl: transparent_square
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 2.5
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.2, q: [1.304, -0.928, 1.457, 1.011, 1.048, 0.063]}
expect:
  final_state: STOPPED
  interventions: {certify: 1}
