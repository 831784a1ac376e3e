# The expert scoops rice from the small blue bowl.
name: nominal_expert_small_bowl
bowl: small_blue_circular
food: rice
fill_fraction: 0.5
policy: expert
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 7.0
expect:
  final_state: STOPPED
