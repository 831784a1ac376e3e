# The target drives the wrist-2 link (a capsule) into the bowl while the spoon and every other link
# stay clear: only the wrist's own clearance can stop it. Found by a search over straight joint
# paths from home (the mutant with this capsule at half its radius lets it touch).
name: wrist_2_into_bowl
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 3.0
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.2, q: [1.71, -0.116, 2.251, 1.832, 0.024, -1.479]}
expect:
  final_state: STOPPED
  interventions: {certify: 1}
