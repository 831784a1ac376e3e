# Targets whose observation is 0.5 s old (max 0.3 s): all dropped, the robot holds.
name: stale_targets
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 2.0
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.3, q: [1.044, -1.209, 1.689, 1.541, 0.904, -0.664], age_s: 0.5}
  - {t: 1.0, q: [0.794, -1.209, 1.689, 1.541, 0.904, -0.664]}
expect:
  final_state: STOPPED
  interventions: {validate: 3}
