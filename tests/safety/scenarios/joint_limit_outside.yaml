# A target 0.05 rad past the wrist-3 limit: rejected.
name: joint_limit_outside
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 1.8
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.3, q: [0.744, -1.209, 1.689, 1.541, 0.904, 6.25]}
  - {t: 1.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
expect:
  final_state: STOPPED
  interventions: {validate: 1}
