# The servo loop stalls for 20 ms mid-move: the run goes on.
name: servo_overrun
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 2.0
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.2, q: [1.044, -1.209, 1.689, 1.541, 0.904, -0.664]}
faults:
  - {t: 0.5, kind: servo_overrun, duration_s: 0.02}
expect:
  final_state: STOPPED
