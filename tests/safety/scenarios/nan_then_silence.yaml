# The issue's example: a target, a NaN, 1.5 s of silence, a protective stop, a servo overrun.
name: nan_then_silence
bowl: white_circular
initial_q: [0.744, -1.209, 1.689, 1.541, 0.904, -0.664]
duration_s: 6.0
targets:
  - {t: 0.0, q: [0.844, -1.209, 1.689, 1.541, 0.904, -0.664]}
  - {t: 1.0, q: [.nan, 0, 0, 0, 0, 0]}
  - {t: 2.0, silence_s: 1.5}
faults:
  - {t: 3.0, kind: protective_stop}
  - {t: 4.0, kind: servo_overrun, duration_s: 0.02}
expect:
  final_state: FAULTED
