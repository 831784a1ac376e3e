# Wrist 3 target +2 pi from the current angle (the same pose): a full turn, certified all the way.
name: wrap_plus_2pi
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 4.0
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.2, q: [0.744, -1.209, 1.689, 1.541, 0.904, 5.6192]}
expect:
  final_state: STOPPED
