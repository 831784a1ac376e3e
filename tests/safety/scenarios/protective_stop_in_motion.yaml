# A protective stop while the arm moves: FAULTED and at rest within the braking time.
name: protective_stop_in_motion
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 2.0
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.2, q: [0.897, -1.225, 0.928, 2.15, 0.923, -0.447]}
faults:
  - {t: 0.6, kind: protective_stop}
expect:
  final_state: FAULTED
