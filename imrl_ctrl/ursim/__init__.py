"""``imrl-ursim``: a MuJoCo-backed emulator of a UR e-Series controller that the unmodified
``ur_rtde`` client talks to (RTDE on 30004, dashboard on 29999, script on 30003).

- ``codec``: the RTDE wire format (framing, recipes, the name -> type table);
- ``controller``: the emulated controller (robot, safety and runtime state, the control script's
  register state machine, servoJ tracking, stops, the watchdog) around a MuJoCo world;
- ``server``: the sockets, the 500 Hz tick, and the local control socket (faults, telemetry).
"""
