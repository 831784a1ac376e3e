# UR3e (Universal Robots UR3e technical specification): the hardware joint range and speed.
# The safety layer shrinks them (configs/safety/default.yaml: a 0.1 rad position margin, half
# the speed, and conservative acceleration and jerk for feeding).
name: ur3e
joint_names: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]
position_min_rad: [-6.283185, -6.283185, -6.283185, -6.283185, -6.283185, -6.283185]   # +-360 deg
position_max_rad: [6.283185, 6.283185, 6.283185, 6.283185, 6.283185, 6.283185]
velocity_max_rad_s: [3.141593, 3.141593, 3.141593, 6.283185, 6.283185, 6.283185]       # 180 / 360 deg/s
# IK seed of the home pose (spoon level above the bowl): elbow up, wrist toward the bowl.
home_seed_q_rad: [0.56, -1.03, 1.98, 1.56, 0.79, -1.09]
home_height_above_rim_m: 0.10
