# MuJoCo simulation of RAMIEL (the default backend).
defaults:
  - base_mujoco
  - _self_
