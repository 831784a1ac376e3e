# The schema example from the safety-layer issue, verbatim. Its start pose puts the spoon far from
# the bowl, outside the workspace: the layer refuses to start (FAULTED at once, nothing commanded).
name: nan_then_silence_verbatim
bowl: white_circular            # name or path
food: cereal                    # optional, name or path
fill_fraction: 0.5              # optional
initial_q: [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]   # rad
duration_s: 6.0
targets:                        # what the policy outputs, replayed at these times
  - {t: 0.0, q: [0.1, -1.5, 1.5, -1.6, -1.57, 0.0]}
  - {t: 1.0, q: [.nan, 0, 0, 0, 0, 0]}     # any value may be .nan/.inf; the list any length
  - {t: 2.0, silence_s: 1.5}               # the policy sends nothing for 1.5 s
faults:                         # optional
  - {t: 3.0, kind: protective_stop}
  - {t: 4.0, kind: servo_overrun, duration_s: 0.02}
expect:
  final_state: FAULTED
  max_commands: 0
