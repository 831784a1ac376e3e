# From outside the bowl, a target on the other side low in the bowl: the path crosses the wall.
name: sweep_through_bowl_side
bowl: white_circular
initial_q: [1.545, -1.047, 1.409, 0.969, 0.909, 0.378]
duration_s: 3.0
targets:
  - {t: 0.0, q: [1.545, -0.927, 1.409, 0.969, 0.909, 0.378]}
  - {t: 0.5, q: [1.519, -0.851, 1.089, 1.31, 1.487, 0.271]}
expect:
  final_state: STOPPED
  interventions: {certify: 1}
