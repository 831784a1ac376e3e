# Wrist 3 to 6.18 rad, just inside its limit (6.183): a full-speed spin, never past the limit.
name: joint_limit_edge
bowl: white_circular
initial_q: [0.897, -1.087, 1.709, 1.231, 0.923, -0.447]
duration_s: 4.0
targets:
  - {t: 0.0, q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 0.2, q: [0.744, -1.209, 1.689, 1.541, 0.904, 6.18]}
expect:
  final_state: STOPPED
