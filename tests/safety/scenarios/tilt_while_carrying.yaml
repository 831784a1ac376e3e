# Dip into the food, lift, then tip the dish 38 deg (wrist 1): the target is levelled to the bound.
name: tilt_while_carrying
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 6.0
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.2, q: [1.519, -0.866, 0.689, 1.724, 1.487, 0.271]}      # above the entry point, dish tipped 35 deg down
  - {t: 2.0, q: [1.519, -0.851, 1.089, 1.31, 1.487, 0.271]}      # tip 4 cm above the bowl bottom: the spoon may now carry food
  - {t: 3.0, q: [0.967, -1.136, 1.606, 1.293, 0.987, -0.34]}      # lift
  - {t: 3.8, q: [0.799, -1.165, 1.723, 1.462, 0.838, -0.625]}      # 16 cm up, dish 8 deg tip-up
  - {t: 4.6, q: [0.799, -1.165, 1.723, 2.062, 0.838, -0.625]}
expect:
  final_state: STOPPED
  interventions: {level_ik: 1}
