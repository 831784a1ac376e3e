# Into the bowl and back out along safe waypoints: a normal move the layer lets through untouched.
name: move_into_bowl_and_back
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 5.0
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.2, q: [1.519, -0.866, 0.689, 1.724, 1.487, 0.271]}
  - {t: 2.0, q: [1.519, -0.851, 1.089, 1.31, 1.487, 0.271]}
  - {t: 3.0, q: [0.967, -1.136, 1.606, 1.293, 0.987, -0.34]}
  - {t: 3.8, q: [0.799, -1.165, 1.723, 1.462, 0.838, -0.625]}
expect:
  final_state: STOPPED
