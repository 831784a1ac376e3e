# UR3e (Universal Robots UR3e technical specification).
# Joint range +-360 deg on every joint, minus MoveIt Servo's 0.1 rad joint-limit margin.
# Max joint speed 180 deg/s (base, shoulder, elbow), 360 deg/s (wrists); for feeding this
# project runs at half of it. Acceleration 8 rad/s^2 (16 on the wrists): conservative for a spoon near a person
# (the controller allows far more; ada_feeding keeps the end effector at <= 0.15 m/s).
name: ur3e
joint_names: [shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint]
position_min_rad: [-6.183, -6.183, -6.183, -6.183, -6.183, -6.183]
position_max_rad: [6.183, 6.183, 6.183, 6.183, 6.183, 6.183]
velocity_max_rad_s: [1.571, 1.571, 1.571, 3.142, 3.142, 3.142]
acceleration_max_rad_s2: [8.0, 8.0, 8.0, 16.0, 16.0, 16.0]
# IK seed of the home pose (spoon level above the bowl): elbow up, wrist toward the bowl.
home_seed_q_rad: [0.56, -1.03, 1.98, 1.56, 0.79, -1.09]
home_height_above_rim_m: 0.10
