# A 5-element target.
name: wrong_length_short
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 1.8
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.5, q: [0.744, -1.209, 1.689, 1.541, 0.904]}
  - {t: 1.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
expect:
  final_state: STOPPED
  interventions: {validate: 1}
