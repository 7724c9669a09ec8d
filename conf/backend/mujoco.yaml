# MuJoCo simulation of RAMIEL (the default backend). Schema and field docs:
# plugins/mujoco/config.py (MujocoBackendConfig). Physical parameters are NOT here: they
# are all in conf/robot/ramiel.yaml.
defaults:
  - base_mujoco
  - _self_

physics_rate_hz: 2000.0        # MuJoCo timestep 0.5 ms; integer multiple of control_rate_hz
integrator: implicitfast       # euler | implicit | implicitfast
start_pose: seated             # on the landing legs, foot resting on the floor, wires slack
settle_time_s: 1.0
# the sensor models and the plant's losses are in conf/plant/ (plant=ideal|lab)
