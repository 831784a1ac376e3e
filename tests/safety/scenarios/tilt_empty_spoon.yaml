# An empty spoon (it never dipped) may tilt above the bowl: no levelling.
name: tilt_empty_spoon
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 2.0
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.2, q: [0.744, -1.209, 1.689, 2.041, 0.904, -0.664]}
expect:
  final_state: STOPPED
