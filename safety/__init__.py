"""Trajectory safety layer between the policy's joint targets and the robot.

Pure numpy (plus ruckig, mink and python-fcl in their own modules). Imports neither
``imrl_ctrl`` nor ``policies``.
"""
