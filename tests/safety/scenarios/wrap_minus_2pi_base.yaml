# Base target -2 pi (the same pose): the arm would swing a full circle out of the workspace.
name: wrap_minus_2pi_base
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 3.0
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.2, q: [-5.5392, -1.209, 1.689, 1.541, 0.904, -0.664]}
expect:
  interventions: {certify: 1}
