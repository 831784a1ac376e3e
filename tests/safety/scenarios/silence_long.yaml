# The policy is silent for 1.5 s: hold, then stop, FAULTED.
name: silence_long
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 3.0
targets:
  - {t: 0.0, q: [1.044, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.4, silence_s: 1.5}
expect:
  final_state: FAULTED
