# The target jumps by 1.6 rad on the base joint: the spoon would leave the workspace.
name: jump_across_workspace
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 4.0
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.2, q: [-0.856, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 2.5, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
expect:
  final_state: STOPPED
  interventions: {certify: 1}
