# RAMIEL, every physical parameter once (paper Table I and Sec. III; DESIGN.md §1, §5).
# The MuJoCo model, the wire kinematics g(q), J_m(q) and the motor model all read this file.
# Frames: body frame origin = gimbal centre, +z up. Leg frame: +z along the leg towards the
# body; the slide joint moves the leg frame along -z of the (rolled, pitched) gimbal, so at
# slide s the leg-frame origin sits s metres below the gimbal centre.
defaults:
  - base_robot
  - _self_

name: ramiel

body:
  mass_kg: 9.8                       # Table I: body 9.8 kg (motors, frame, gimbal, landing legs)
  inertia_kgm2: [0.225, 0.225, 0.225] # Table I gives one number; used on all three axes
  com_m: [0.0, 0.0, 0.0]
  half_size_m: [0.16, 0.16, 0.10]    # frame box for collision/visual
  box_center_m: [0.0, 0.0, 0.0]
  imu_pos_m: [0.0, 0.0, 0.0]         # IMU at the gimbal centre

gimbal:
  roll_range_rad: [-0.79, 0.79]      # Table I
  pitch_range_rad: [-0.79, 0.79]     # Table I
  slide_range_m: [0.0, 0.8]          # Table I: 0.8 m stroke
  hinge_damping_nms_per_rad: 0.05
  slide_damping_ns_per_m: 0.5
  slide_friction_n: 0.0
  ring_mass_kg: 0.001
  ring_radius_m: 0.04

leg:
  mass_kg: 0.5                       # Table I
  inertia_kgm2: [0.074, 0.074, 0.001] # Table I: 0.074 kg m^2 (transverse)
  com_z_m: 0.30
  top_z_m: 0.87                      # pipe top (leg frame); lifting wires attach at +0.85
  foot_z_m: -0.15                    # rubber foot centre; retracting wires attach here
  pipe_half_width_m: 0.012
  foot_radius_m: 0.025
  foot_friction: 1.0
  foot_solref: [0.005, 1.0]

landing_legs:
  count: 3
  azimuth_deg: [30.0, 150.0, 270.0]
  hinge_radius_m: 0.15
  hinge_z_m: -0.10
  length_m: 0.25
  rest_angle_rad: 0.44               # 25 deg outward from straight down
  spring_stiffness_nm_per_rad: 60.0  # torsion springs
  spring_damping_nms_per_rad: 2.0
  range_rad: [-0.2, 0.9]             # relative to the rest angle, + = splays outward
  mass_kg: 0.05
  foot_radius_m: 0.02

# Wires 0-2 extend the leg (pull the leg top down past the body: lift the body);
# wires 3-5 retract it (pull the foot up). Geometry not published; this set positively
# spans the joint forces over the whole range (DESIGN.md §5): for each set the extended
# leg axis passes inside the triangle of its body anchors at every tilt.
wires:
  - {body_anchor_m: [0.10, 0.173205, -0.05], leg_anchor_m: [0.0, 0.0, 0.85]}    # lift, az 60
  - {body_anchor_m: [-0.20, 0.0, -0.05], leg_anchor_m: [0.0, 0.0, 0.85]}        # lift, az 180
  - {body_anchor_m: [0.10, -0.173205, -0.05], leg_anchor_m: [0.0, 0.0, 0.85]}   # lift, az 300
  - {body_anchor_m: [0.30, 0.0, 0.05], leg_anchor_m: [0.0, 0.0, -0.15]}         # retract, az 0
  - {body_anchor_m: [-0.15, 0.259808, 0.05], leg_anchor_m: [0.0, 0.0, -0.15]}   # retract, az 120
  - {body_anchor_m: [-0.15, -0.259808, 0.05], leg_anchor_m: [0.0, 0.0, -0.15]}  # retract, az 240

wire:
  diameter_m: 0.002                  # Zylon core
  max_tension_n: 230.0               # Table I: 230 N at 50 A
  breaking_tension_n: 1000.0
  elongation_at_max_tension: 0.01    # ~1 % at 230 N
  solreflimit_timeconst_s: 0.003     # 230 N stretches 0.5-0.6 mm (0.06-0.1 %): stiffer than Table I (~1 %), see plugins/mujoco/README.md
  solreflimit_dampratio: 1.0
  spool_virtual_length_m: 1.5

# Motor constants derived from Table I (see plugins/mujoco/README.md):
#   Kt = 230 N * 0.01 m / 2.5 / 50 A                      = 0.0184 N m/A  (4.6 N of wire per A)
#   Ke = 70 V / (15 m/s / 0.01 m * 2.5)                    = 0.018667 V s/rad
#   R  = (70 V - Ke * (10.7 m/s / 0.01 m * 2.5)) / 50 A    = 0.4013 ohm
#   rotor inertia: 0.5 kg equivalent wire mass = J (2.5/0.01)^2  ->  J = 8.0e-6 kg m^2
motor:
  supply_voltage_v: 70.0
  current_limit_a: 50.0
  torque_constant_nm_per_a: 0.0184
  back_emf_v_s_per_rad: 0.018667
  winding_resistance_ohm: 0.4013
  rotor_inertia_kgm2: 8.0e-6
  reduction: 2.5
  pulley_radius_m: 0.01              # 20 mm winding pulley
  spool_friction_n: 0.05
  spool_damping_ns_per_m: 0.0
  encoder_counts_per_rev: 16384

instance:
  seed: 0                            # one power-up of the robot: encoder zero offsets, slack
  encoder_offset_range_m: [-1.0, 1.0]
  initial_slack_range_m: [0.005, 0.04]

seated_height_m: 0.35                # gimbal height when resting on the landing legs
seated_slide_m: 0.161                # settled seated slide (measured in the model)
