# A big jump to 0.3 m above the bowl, inside the workspace: executed under the limits.
name: jump_far_above
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 3.5
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.2, q: [0.897, -1.225, 0.928, 2.15, 0.923, -0.447]}
  - {t: 2.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
expect:
  final_state: STOPPED
