# One NaN in a target: dropped, the robot keeps the last safe target.
name: nan_target
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 2.0
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.5, q: [.nan, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 1.0, q: [0.844, -1.209, 1.689, 1.541, 0.904, -0.664]}
expect:
  final_state: STOPPED
  interventions: {validate: 1}
