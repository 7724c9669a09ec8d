# The real robot over CAN (python-can). Schema and field docs: plugins/wire_modules/config.py
# (WireModulesBackendConfig); the protocol: plugins/wire_modules/README.md and the DBC.
# backend.interface=virtual runs the emulator of the wire modules in-process (lockstep).
defaults:
  - base_wire_modules
  - _self_

interface: socketcan           # python-can interface: socketcan, pcan, kvaser, slcan, gs_usb, virtual
buses:                         # one classic 1 Mbit/s bus per module: 70 % / 42 % / 42 % load at 1 kHz
  - {channel: can0, bitrate: 1000000, fd: false, modules: [1], body: true}
  - {channel: can1, bitrate: 1000000, fd: false, modules: [2]}
  - {channel: can2, bitrate: 1000000, fd: false, modules: [3]}
bus_load_budget: 0.8
max_tension_n: 230.0           # bring-up on a stand: backend.max_tension_n=30
max_feedback_age_ms: 3.0
hold_tension_n: 0.0
max_overruns: 5
pose_source: auto              # virtual: emulated; else realsense (pip install pyrealsense2)
emulator:
  watchdog_ms: 20.0
  inject: none                 # drop|delay|freeze|garbage|bus_off|stop_heartbeat|snap|drive_fault|wrong_node|bad_dlc
  inject_at_s: 0.5
  inject_module: 1
