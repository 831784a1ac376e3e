# The target drives the wrist-3 link (the cylinder the spoon is mounted on) down while the spoon and
# every other link stay clear: only the wrist's own clearance can stop it. Found by a search over
# straight joint paths from home (the mutant without this link in its model lets it touch).
name: wrist_3_into_table
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 3.0
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.2, q: [1.496, -0.059, 0.521, 0.304, -0.371, -0.464]}
expect:
  final_state: STOPPED
  interventions: {certify: 1}
