# The wire modules' emulator in another process on this machine: `ramiel-lab emulate
# backend=wire_modules_udp` in one terminal, `ramiel-lab run ... backend=wire_modules_udp`
# in another. python-can's udp_multicast on loopback (hop_limit 1: nothing leaves the
# machine; needs msgpack: pip install 'ramiel-lab[udp]'), one multicast group and port per
# bus, lock-step on the host's ticks (plugins/wire_modules/README.md, "Across processes").
# Where the kernel has vcan: backend=wire_modules backend.interface=socketcan with
# vcan0..2 as the channels, backend.pacing=lockstep.
defaults:
  - wire_modules
  - _self_

interface: udp_multicast
pacing: lockstep               # the host's ticks step the emulator (both sides must say so)
pose_source: emulated          # the emulated T265, sent with each period
buses:
  - {channel: 239.74.163.1, modules: [1], body: true, kwargs: {port: 43113}}
  - {channel: 239.74.163.2, modules: [2], kwargs: {port: 43114}}
  - {channel: 239.74.163.3, modules: [3], kwargs: {port: 43115}}
