# The backend fails mid-move: stop, FAULTED.
name: backend_error
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 1.5
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.2, q: [1.044, -1.209, 1.689, 1.541, 0.904, -0.664]}
faults:
  - {t: 0.5, kind: backend_error}
expect:
  final_state: FAULTED
