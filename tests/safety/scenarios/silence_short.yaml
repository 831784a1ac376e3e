# The policy is silent for 0.6 s in a move: the robot decelerates and holds, then resumes.
name: silence_short
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 2.5
targets:
  - {t: 0.0, q: [1.044, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.4, silence_s: 0.6}
  - {t: 1.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
expect:
  final_state: STOPPED
  interventions: {watchdog: 1}
