# The expert scoops jello (semi-solid) through the full layer.
name: nominal_expert_jello
bowl: white_circular
food: jello
fill_fraction: 0.5
policy: expert
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 7.5
expect:
  final_state: STOPPED
