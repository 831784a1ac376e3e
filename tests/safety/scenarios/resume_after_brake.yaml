# An unsafe target, then a safe one: the robot brakes, holds, and resumes.
name: resume_after_brake
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 3.0
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.2, q: [1.043, -0.797, 1.715, 0.77, 1.059, -0.237]}
  - {t: 1.5, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
expect:
  final_state: STOPPED
  interventions: {certify: 1}
