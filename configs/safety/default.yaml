# Safety layer defaults (safety/, configured through imrl_ctrl/config.py SafetyConfig).
# Every number says where it comes from. Frames: the UR base frame; the workspace and the rim
# are relative to the bowl origin (the centre of the bowl's bottom face, on the table).
limits:
  # UR3e hardware range and speed are in configs/robot/ur3e.yaml; these shrink them.
  position_margin_rad: 0.1          # MoveIt Servo joint_limit_margin
  velocity_scale: 0.5               # half of UR3e max: 90 deg/s base/shoulder/elbow, 180 deg/s wrists
  # conservative for a spoon near a person (the controller allows far more); the expert's
  # scoops need about a third of it
  acceleration_max_rad_s2: [8.0, 8.0, 8.0, 16.0, 16.0, 16.0]
  # full acceleration is reached in 20 ms (Franka allows 7500 rad/s^3; UR publishes none); at 100 the
  # tracking lagged so far that the expert's handle met the certification margin at the rim
  jerk_max_rad_s3: [400.0, 400.0, 400.0, 800.0, 800.0, 800.0]
validation:
  max_target_age_s: 0.3             # older targets are dropped (3 policy periods at 10 Hz)
workspace:
  # the spoon tip stays in this box around the bowl (ada_feeding: workspace walls)
  half_extent_xy_m: [0.25, 0.25]
  z_min_m: 0.0                      # the table top
  z_max_m: 0.45
carry:
  # The spoon is "loaded" from the moment its tip dips below the rim plane over the bowl until the
  # scoop ends (executor.new_segment). A loaded spoon whose tip is more than carry_zone_height_m
  # above the rim plane is in the carry zone: its tilt must stay within tilt_max_deg.
  carry_zone_height_m: 0.02
  tilt_max_deg: 15.0                # the expert carries at 6-10 deg tip-up; 15 deg keeps food in the dish
  # targets of a loaded spoon are projected level from this far BELOW the carry zone, so the
  # setpoints (which lag the targets) are level before they cross into it
  projection_lead_m: 0.02
margins:
  # spoon to bowl and table: the dish works inside the bowl, close to floor and wall like a person's
  # spoon, but never touches it (the expert plans 6 mm; with 2 mm it lost jello scoops near the floor)
  spoon_m: 0.001
  arm_m: 0.02                       # arm links to bowl and table (Polymetis uses 0.05 m in free space)
  # The margins above are what the MEASURED robot keeps (the oracle of imrl-safety-check checks them
  # on MuJoCo's state). The setpoints are certified with the margins plus this envelope: how far any
  # point of the simulated UR3e strayed from where its setpoints put it, 1.3 mm at most over the
  # scenario suite (tracking_envelope in imrl-safety-check --json; 4 mm only while the servo loop
  # stalls). Measure it again for another robot or backend.
  tracking_envelope_m: 0.0015
level_ik:
  solver: daqp                      # DESIGN: 10x faster than osqp and exact; osqp selectable
  # levelled targets aim this far below the bound: the joint-space path between two targets
  # bulges in tilt, and one that met the bound would park the robot on it
  aim_below_bound_deg: 4.0
  max_iterations: 8
  position_tolerance_m: 0.002
certification:
  # The stop from each candidate setpoint is certified in pieces: one check at a piece's midpoint
  # with the margins grown by how far the robot can move in half the piece. A piece that fails is
  # halved until it spans sample_spacing_m of motion; failing there refuses the candidate.
  sample_spacing_m: 0.002
  max_samples: 32                   # checks per box search at most (each ~30-60 us); past it, refuse
  # Certify ahead (issue 11): each new target is planned and certified for horizon_s (two policy
  # periods: one is late, the robot still tracks), with the stop from points at most checkpoint_s
  # apart (20 ms) along it; the servo tick only samples the committed segment. The horizon must end
  # before the silence watchdog's hold (hold_after_s).
  horizon_s: 0.2
  checkpoint_s: 0.02
watchdog:
  hold_after_s: 0.3                 # policy silent: decelerate and hold (ada_feeding fails within 0.5 s)
  stop_after_s: 1.0                 # still silent: stop, FAULTED (Polymetis: 1 s without a command)
  late_tick_fault_count: 50         # servo deadlines missed in a row: FAULTED
  # a measured joint this far from the setpoint commanded the tick before: FAULTED (a robot that far
  # off is not on the path the layer certified: a lagging controller, a collision, the slider).
  # 0.1 (5x the largest error over RTDE on a quiet machine, 0.021) tripped on wrist_3 against the
  # arm-only emulator when this 2-core machine was loaded; 0.25 is 40 ms of wrist_3 at full speed
  tracking_fault_rad: 0.25
