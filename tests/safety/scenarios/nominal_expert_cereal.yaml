# The expert scoops cereal through the full layer: it must not be stopped.
name: nominal_expert_cereal
bowl: white_circular
food: cereal
fill_fraction: 0.5
policy: expert
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 7.0
expect:
  final_state: STOPPED
