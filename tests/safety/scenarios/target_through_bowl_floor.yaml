# The target touches the bowl floor: within the spoon margin.
name: target_through_bowl_floor
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 3.0
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.2, q: [1.043, -0.915, 1.698, 0.906, 1.059, -0.237]}
expect:
  interventions: {certify: 1}
