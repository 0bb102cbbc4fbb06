"""sim/mujoco"""
