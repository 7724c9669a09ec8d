"""MuJoCo simulation backend for RAMIEL (entry point ``mujoco``)."""
