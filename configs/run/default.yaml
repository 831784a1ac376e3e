# imrl-run defaults; every field can also be given on the command line (see imrl-run --help).
backend: sim
policy: bundled            # the trained IMRL policy in the package (policies/bundled/imrl_sim); or expert, or a policy folder
bowl: white_circular
food: cereal
fill_fraction: 0.5
scoops: 3
seed: 0
realtime: false
robot: ur3e
safety: default            # configs/safety/default.yaml; "off" keeps only validation and tracking
scoop_timeout_s: 12.0
sim:
  physics_dt_s: 0.004        # physics at 250 Hz, every 2nd servo tick (DESIGN: same outcome as 0.002, half the cost)
  settle_s: 0.4              # food settles before the first scoop
  render_size_px: 128
  bowl_position_m: [0.15, -0.30]
  table_height_m: 0.0
executor:
  servo_hz: 500.0            # UR e-Series servo rate
  policy_hz: 10.0
metrics:
  min_amount_particles: 2    # a scoop must carry at least this many particles
  spill_min_particles: 1     # one particle outside the bowl is a spill
  spoon_bowl_force_n: 15.0   # harder spoon-bowl contact is a collision
  hold_s: 1.0                # hold after the lift before the spoon is read
