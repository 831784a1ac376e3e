# The policy never speaks: the robot holds and the watchdog faults the run.
name: silent_from_start
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 2.5
targets:
  - {t: 2.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
expect:
  final_state: FAULTED
