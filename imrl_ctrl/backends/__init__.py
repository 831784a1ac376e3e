"""Robot backends: the MuJoCo simulation (``mujoco``) and, later, a real UR over RTDE."""
