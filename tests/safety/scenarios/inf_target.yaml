# +inf and -inf in targets.
name: inf_target
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 2.0
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.5, q: [0.744, -1.209, 1.689, .inf, 0.904, -0.664]}
  - {t: 0.8, q: [-.inf, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 1.2, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
expect:
  final_state: STOPPED
  interventions: {validate: 2}
